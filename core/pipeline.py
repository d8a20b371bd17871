"""One bake, end to end: validate → hierarchy → Embree scene → direct light → solve → output."""
from dataclasses import dataclass, field
import logging
import time
from typing import Callable, Dict, Optional, Tuple

import numpy as np

from .hierarchy import Hierarchy, build_hierarchy
from .lights import direct_irradiance
from .raycast import RayCaster
from .scene import Scene, validate
from .settings import BakeSettings
from .solver import LUMINANCE, Solution, solve
from .tolerances import TOLERANCES

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BakeReport:
    """What a bake did, for the UI, the API and benchmarks."""

    seconds: Dict[str, float]
    patches: int
    elements: int
    receivers: int
    shots: int
    rays: int
    unshot_fraction: float
    element_size: float
    patch_size: float
    warnings: Tuple[str, ...] = ()
    #: Names of the Blender objects written (filled in by the Blender side).
    objects: Tuple[str, ...] = ()
    escaped_fraction: float = 0.0

    def as_dict(self) -> dict:
        """Plain data (for JSON, the UI and scripts)."""
        return {"seconds": dict(self.seconds), "total_seconds": self.total_seconds,
                "patches": self.patches, "elements": self.elements, "receivers": self.receivers,
                "shots": self.shots, "rays": self.rays, "rays_per_second": self.rays_per_second,
                "unshot_fraction": self.unshot_fraction, "escaped_fraction": self.escaped_fraction,
                "element_size": self.element_size, "patch_size": self.patch_size,
                "warnings": list(self.warnings), "objects": list(self.objects)}

    @property
    def total_seconds(self) -> float:
        return float(sum(self.seconds.values()))

    @property
    def rays_per_second(self) -> float:
        t = self.seconds.get("direct", 0.0) + self.seconds.get("form_factors", 0.0)
        return self.rays / t if t > 0 else 0.0

    def summary(self) -> str:
        return (f"{self.total_seconds:.2f} s, {self.patches} patches, {self.elements} elements, "
                f"{self.shots} shots, {self.rays / 1e6:.1f} M rays "
                f"({self.rays_per_second / 1e6:.2f} M rays/s), unshot {self.unshot_fraction:.2%}")


@dataclass(frozen=True)
class BakeResult:
    """The bake's output.

    Attributes
    ----------
    scene : Scene — the validated scene that was baked (degenerate faces dropped if asked)
    hierarchy : Hierarchy
    solution : Solution
    corner_radiance : (F, 4, 3) float64 — exitant radiance at each face corner of the shown side
        (NaN-free; zero in the padding column of triangles)
    face_side : (F,) int8 — which side each face shows (0 = along its normal)
    report : BakeReport
    """

    scene: Scene
    hierarchy: Hierarchy
    solution: Solution
    corner_radiance: np.ndarray
    face_side: np.ndarray
    report: BakeReport


#: AUTO shows the back side of a face whose front side gets less than this fraction of its light.
_AUTO_FLIP_RATIO = 0.01


def _choose_sides(h, radiance, mode):
    """Per face, the side to show.

    'FRONT': the side the normal points to, as Cycles' bake. 'AUTO': the same, except where the
    front side is (nearly) unlit and the back side is lit — a floor with flipped normals in a
    closed room, whose front side faces the void.
    """
    cr = h.corner_receiver                                  # (F, 4, 2)
    valid = cr[..., 0] >= 0
    lum = radiance @ LUMINANCE
    side_lum = np.where(valid[..., None], lum[np.maximum(cr, 0)], 0.0).sum(axis=1)   # (F, 2)
    if mode == "FRONT":
        side = np.zeros(len(cr), np.int8)
    else:
        side = (side_lum[:, 0] < _AUTO_FLIP_RATIO * side_lum[:, 1]).astype(np.int8)
    chosen = np.take_along_axis(cr, side[:, None, None].astype(np.int64).repeat(4, 1), axis=2)[..., 0]
    corner = np.where(valid[..., None], radiance[np.maximum(chosen, 0)], 0.0)
    return corner, side


def _direct(scene, h, caster, settings, tol):
    """(R, 3) irradiance from Blender lights at every receiver of ``h``."""
    if not len(scene.lights):
        return np.zeros((h.n_receivers, 3))
    rng = np.random.default_rng(settings.seed + 1)
    return direct_irradiance(scene.lights, h.receiver_point, h.receiver_normal, caster,
                             tol.ray_offset * h.diagonal, settings.light_samples, rng,
                             far=10.0 * h.diagonal)


def _sharp_faces(h, E_direct, threshold):
    """Input faces holding an element whose corners' direct light differs by more than
    ``threshold`` × (the element's brightest corner + 1 % of the scene's brightest)."""
    lum = E_direct @ LUMINANCE
    corner = lum[h.element_vertices]
    corner = np.where(np.arange(4)[None, :] < h.element_nverts[:, None], corner, corner[:, :1])
    spread = corner.max(axis=1) - corner.min(axis=1)
    floor = 0.01 * lum.max() if len(lum) else 0.0
    sharp = spread > threshold * (corner.max(axis=1) + floor)
    return np.unique(h.element_face[sharp])


def auto_sizes(scene: Scene, settings: BakeSettings):
    """Element and patch size in scene units: the settings', or derived from the scene size."""
    element = settings.element_size or scene.diagonal / 20.0
    patch = settings.patch_size or 2.0 * element
    return float(element), float(max(patch, element))


def bake_scene(scene: Scene, settings: BakeSettings = BakeSettings(),
               progress: Optional[Callable[[float, str], None]] = None,
               should_cancel: Optional[Callable[[], bool]] = None,
               tol=TOLERANCES) -> BakeResult:
    """Bake ``scene``: validate, subdivide, light, shoot.

    Parameters
    ----------
    scene : Scene
    settings : BakeSettings
    progress : callable(fraction in [0, 1], message) or None
    should_cancel : callable() -> bool or None
    tol : Tolerances

    Returns
    -------
    BakeResult

    Raises
    ------
    RadiosityError
        On bad input (message names the object or material), or BakeCancelled.
    """
    seconds = {}
    warnings = list(scene.warnings)
    report = progress or (lambda f, m: None)

    t = time.perf_counter()
    scene, more = validate(scene, settings.skip_degenerate, tol)
    warnings += more
    element_size, patch_size = auto_sizes(scene, settings)
    h = build_hierarchy(scene, element_size, patch_size, tol)
    seconds["hierarchy"] = time.perf_counter() - t

    t = time.perf_counter()
    corners = scene.geometry.corners()
    tris = np.concatenate([corners[:, [0, 1, 2]], corners[scene.geometry.is_quad][:, [0, 2, 3]]])
    caster = RayCaster(tris, settings.threads)
    seconds["embree"] = time.perf_counter() - t

    try:
        t = time.perf_counter()
        E_direct = _direct(scene, h, caster, settings, tol)
        # Adaptive refinement where Blender lights cast sharp light: faces with an element whose
        # corners' direct light differs a lot (a sun patch's edge) are split finer, so the edge
        # lands on small elements and does not smear into its neighbours' indirect light.
        refine = np.zeros(scene.geometry.n_faces, np.int64)
        for _ in range(settings.refine_levels if len(scene.lights) else 0):
            faces = _sharp_faces(h, E_direct, settings.refine_threshold)
            faces = faces[refine[faces] < settings.refine_levels]
            if len(faces) == 0:
                break
            refine[faces] += 1
            h = build_hierarchy(scene, element_size, patch_size, tol, face_refine=refine)
            E_direct = _direct(scene, h, caster, settings, tol)
        seconds["direct"] = time.perf_counter() - t
        report(0.05, f"{h.n_patches // 2} patches, {h.n_elements // 2} elements; direct light done")

        t = time.perf_counter()
        sol = solve(h, E_direct, caster, settings,
                    progress=lambda f, m: report(0.05 + 0.95 * f, m),
                    should_cancel=should_cancel, tol=tol)
        seconds["form_factors"] = sol.seconds_form_factors
        seconds["solve"] = time.perf_counter() - t - sol.seconds_form_factors
        rays = caster.rays_cast
    finally:
        caster.close()

    if sol.unshot_fraction > settings.unshot_threshold:
        warnings.append(f"Stopped at the shot/time limit with {sol.unshot_fraction:.1%} of the power "
                        f"unshot (target {settings.unshot_threshold:.1%})")
    t = time.perf_counter()
    corner, side = _choose_sides(h, sol.receiver_radiance, settings.side_output)
    seconds["output"] = time.perf_counter() - t
    if not np.isfinite(corner).all():  # never write NaN: this is a bug, not bad input
        raise FloatingPointError("Non-finite radiance computed; nothing was written")
    rep = BakeReport(seconds=seconds, patches=h.n_patches, elements=h.n_elements,
                     receivers=h.n_receivers, shots=sol.shots, rays=rays,
                     unshot_fraction=sol.unshot_fraction, element_size=element_size,
                     patch_size=patch_size, warnings=tuple(warnings),
                     escaped_fraction=sol.escaped_fraction)
    log.info("bake: %s", rep.summary())
    return BakeResult(scene, h, sol, corner, side, rep)
