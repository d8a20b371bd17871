"""One bake, end to end: validate → hierarchy → Embree scene → direct light → solve → output."""
from dataclasses import dataclass, replace
import logging
import time
from typing import Callable, Dict, Optional, Tuple

import numpy as np

from .hierarchy import Hierarchy, build_hierarchy, refine, with_materials
from .imprint import Imprinted, imprint
from .lights import direct_irradiance, light_irradiance
from .memory import check_memory
from .glass import glass_caster, glazed
from .portals import with_openings
from .raycast import RayCaster
from .scene import POINT, SPOT, Scene, validate
from .settings import BakeSettings
from .solver import LUMINANCE, Solution, form_factor_rows, gather_steps, scatter, solve_steps
from .steps import Step, drive, mapped, scaled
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
    #: Shadow rays the solve did not cast because the pair was known unoccluded.
    rays_skipped: int = 0
    #: Side-0 elements per quadtree level.
    element_levels: Tuple[int, ...] = ()
    #: The solver that ran ("PROGRESSIVE", "GAUSS_SEIDEL", "JACOBI") and its steps (shooting
    #: steps or sweeps).
    solver: str = "PROGRESSIVE"
    iterations: int = 0
    #: What the solve left to the ambient term, relative to the mean exitant radiance: a bound on
    #: the remaining solver error (not the discretisation's).
    error_estimate: float = 0.0
    #: Power entering the solve and where it went, W (luminance): emitted_w, absorbed_w,
    #: escaped_w, discretization_w, unshot_w, and balance_error = |emitted − absorbed − escaped −
    #: discretization − unshot| / emitted (see solver.EnergyBalance).
    energy: Dict[str, float] = None
    #: Lightmap images written (filled in by the Blender side) and texels baked.
    lightmaps: Tuple[str, ...] = ()
    lightmap_texels: int = 0
    #: Whether this was a relight: the geometry-dependent work came from an earlier bake's cache.
    relit: bool = False

    def as_dict(self) -> dict:
        """Plain data (for JSON, the UI and scripts). Patches, elements and receivers are
        counted per side, as :meth:`summary` counts them (the fields count both sides)."""
        return {"seconds": dict(self.seconds), "total_seconds": self.total_seconds,
                "patches": self.patches // 2, "elements": self.elements // 2,
                "receivers": self.receivers // 2,
                "shots": self.shots, "rays": self.rays, "rays_per_second": self.rays_per_second,
                "unshot_fraction": self.unshot_fraction, "escaped_fraction": self.escaped_fraction,
                "element_size": self.element_size, "patch_size": self.patch_size,
                "warnings": list(self.warnings), "objects": list(self.objects),
                "rays_skipped": self.rays_skipped, "element_levels": list(self.element_levels),
                "solver": self.solver, "iterations": self.iterations,
                "error_estimate": self.error_estimate, "energy": dict(self.energy or {}),
                "lightmaps": list(self.lightmaps), "lightmap_texels": self.lightmap_texels,
                "relit": self.relit}

    @property
    def total_seconds(self) -> float:
        return float(sum(self.seconds.values()))

    @property
    def rays_per_second(self) -> float:
        t = self.seconds.get("direct", 0.0) + self.seconds.get("form_factors", 0.0)
        return self.rays / t if t > 0 else 0.0

    def summary(self) -> str:
        steps = (f"{self.shots} progressive shots" if self.solver == "PROGRESSIVE"
                 else f"{self.iterations} {self.solver.replace('_', '-').title()} sweeps")
        # Patches and elements per side (each face has a front and a back).
        return (f"{self.total_seconds:.2f} s{' (relit)' if self.relit else ''}, "
                f"{self.patches // 2} patches, "
                f"{self.elements // 2} elements, {steps}, {self.rays / 1e6:.1f} M rays "
                f"({self.rays_per_second / 1e6:.2f} M rays/s), "
                f"unshot {self.unshot_fraction:.2%}, error ≤ {self.error_estimate:.2%}")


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
    #: (F,) int64 — the hierarchy's face for each face of :attr:`scene` (they differ where faces
    #: coincide: only the first of each set takes part in the light transport), and (F,) bool —
    #: whether the face is that one's flipped twin. None: the identity.
    face_map: Optional[np.ndarray] = None
    face_flip: Optional[np.ndarray] = None
    #: (R, 3) float64 — the Blender lights' direct irradiance at every receiver of
    #: :attr:`hierarchy`, as the solve used it (None: no lights).
    direct_irradiance: Optional[np.ndarray] = None
    #: The bake's :class:`BakeCache` when it was asked to keep one (or relit from one).
    cache: Optional["BakeCache"] = None
    #: The faces the hierarchy was built on: those of :attr:`scene` (less coincident copies) cut
    #: along the outlines of faces pressed against them (:mod:`core.imprint`). None: uncut.
    imprint: Optional[Imprinted] = None
    #: Objects with faces lit far more inside than at their corners (see
    #: :func:`lit_between_corners_warning`): their colour attribute cannot show that light.
    lit_between_corners: Tuple[str, ...] = ()

    def hierarchy_face(self, face, points=None):
        """(hierarchy face (k,), flipped (k,)) for faces of :attr:`scene`; where faces were cut
        into pieces, the piece holding each of ``points`` (k, 3) (without points, the first)."""
        face = np.asarray(face, np.int64)
        if self.face_map is None:
            flip = np.zeros(len(face), bool)
        else:
            face, flip = self.face_map[face], self.face_flip[face]
        if self.imprint is None:
            return face, flip
        if points is None:
            return self.imprint.start[face], flip
        return self.imprint.piece_at(face, np.asarray(points, np.float64), self.hierarchy), flip

    def hierarchy_faces(self, face):
        """(hierarchy faces (k,) — the pieces of one face of :attr:`scene` —, flipped)."""
        red = face if self.face_map is None else int(self.face_map[face])
        flip = False if self.face_map is None else bool(self.face_flip[face])
        if self.imprint is None:
            return np.array([red]), flip
        return np.arange(self.imprint.start[red], self.imprint.start[red + 1]), flip

    def hidden_at(self, face, points):
        """(k,) bool: world ``points`` (k, 3) on faces ``face`` (k,) of :attr:`scene` that lie
        where the face is pressed against a coplanar one (a ceiling under a housing's top, the
        top itself): nobody sees them."""
        face = np.asarray(face, np.int64)
        if self.imprint is None:
            return np.zeros(len(face), bool)
        points = np.asarray(points, np.float64)
        piece, _ = self.hierarchy_face(face, points)
        elem, _ = self.hierarchy.locate_points(piece, points)
        return (elem < 0) | self.imprint.hidden[np.maximum(piece, 0)]

    def radiance_at(self, face, points):
        """Exitant radiance (k, 3) of the shown side at world ``points`` (k, 3) lying on faces
        ``face`` (k,) of :attr:`scene` (the validated scene: validation may split warped quads and
        so renumber faces): interpolated over the element holding each point (zero off the face).
        """
        return self.values_at(face, points, self.solution.receiver_radiance)

    def values_at(self, face, points, values, reached=None):
        """Per-receiver ``values`` (R, c) of the shown side interpolated at world ``points``
        (k, 3) on faces ``face`` (k,) of :attr:`scene` → (k, c); zero off the face.

        reached : (R,) bool or None — where given, the element's corners that are False (no
        light ever reached them: under an object standing on the face) are left out of the
        interpolation wherever another corner of the element is True.
        """
        h = self.hierarchy
        face = np.asarray(face, np.int64)
        side = self.face_side[face].astype(np.int64)
        face, flip = self.hierarchy_face(face, points)
        side = side ^ flip.astype(np.int64)
        elem, wts = h.locate_points(face, np.asarray(points, np.float64))
        e = np.maximum(elem, 0) + side * (h.n_elements // 2)
        corner = h.element_vertices[e]
        if reached is not None:
            live = wts * reached[corner]
            total = live.sum(axis=1, keepdims=True)
            wts = np.where(total > 0, live / np.where(total > 0, total, 1.0), wts)
        vals = np.einsum("kc,kcj->kj", wts, values[corner])
        return np.where((elem >= 0)[:, None], vals, 0.0)

    def shown_side(self, face):
        """(k,) int64: the hierarchy side (0 along the normal) that faces ``face`` of
        :attr:`scene` show, after coincident faces are mapped to the one that took part."""
        face = np.asarray(face, np.int64)
        _, flip = self.hierarchy_face(face)
        return self.face_side[face].astype(np.int64) ^ flip.astype(np.int64)


#: Warn where a face's light inside is this many times the brightest of its own corners …
_BETWEEN_CORNERS = 10.0
#: … and at least this share of the brightest light in the scene's receivers.
_BETWEEN_CORNERS_FLOOR = 0.05
#: Receivers whose face corners are compared at once (about 100 bytes each).
_CORNER_CHUNK = 1 << 18


def _lit_between_corners(h, radiance, geometry):
    """Names of the objects with faces whose light falls between their corners (a lamp's spot
    inside one face of a 10 km ground plane): a colour attribute on the corners shows them
    dark — the right values there, not what the user expects to see."""
    R0 = h.n_receivers // 2
    lum = np.maximum(radiance[:R0], radiance[R0:]) @ LUMINANCE
    W = h.grid.width
    face = h.receiver_key // (W * W)
    at_corner = np.zeros(R0, bool)
    for a in range(0, R0, _CORNER_CHUNK):        # (chunk, 4, 3) at a time, not (R0, 4, 3)
        b = min(a + _CORNER_CHUNK, R0)
        c = h.grid.corners[face[a:b]]
        d = np.linalg.norm(c - h.receiver_position[a:b, None, :], axis=2).min(axis=1)
        at_corner[a:b] = d <= 1e-9 * max(h.diagonal, 1e-300)
    F = len(h.grid.corners)
    inside = np.zeros(F)
    np.maximum.at(inside, face, lum)
    corners = np.zeros(F)
    np.maximum.at(corners, face[at_corner], lum[at_corner])
    top = float(lum.max()) if len(lum) else 0.0
    bad = (inside > _BETWEEN_CORNERS * corners) & (inside >= _BETWEEN_CORNERS_FLOOR * top) & \
        (top > 0)
    objects = np.unique(geometry.face_object[np.flatnonzero(bad)])
    return tuple(geometry.object_names[k] for k in objects)


def lit_between_corners_warning(names):
    """The warning for :attr:`BakeResult.lit_between_corners` (colour-attribute outputs)."""
    listed = ", ".join(f"'{n}'" for n in names[:5]) + \
        (f" and {len(names) - 5} more" if len(names) > 5 else "")
    return (f"{listed}: light falls inside faces far larger than it (faces lit "
            f"≥ {_BETWEEN_CORNERS:g}× more inside than at their corners — a lamp's spot on one "
            "huge face): a colour attribute holds the corners and shows them dark; subdivide the "
            "mesh there, or bake a lightmap")


#: Warn when more than this share of the emitted power is lost to discretisation.
_LOSS_WARNING = 0.05

#: AUTO shows the back side of a face whose front side gets less than this fraction of its light.
_AUTO_FLIP_RATIO = 0.01


def _choose_sides(cr, radiance, mode, hidden=None):
    """Per face, the side to show.

    'FRONT': the side the normal points to, as Cycles' bake. 'AUTO': the same, except where the
    front side is (nearly) unlit and the back side is lit — a floor with flipped normals in a
    closed room, whose front side faces the void. Nearly unlit against the back *and* against the
    scene: a luminaire housing's outside is lit by the room, its inside far more by the lamp's
    back, and the outside is the one people see. Faces ``hidden`` (F,) bool — pressed against a
    coplanar face, the housing's top on the ceiling — show their front, as Cycles' bake does.
    """
    valid = cr[..., 0] >= 0                                 # cr: (F, 4, 2) corner receivers
    lum = radiance @ LUMINANCE
    side_lum = np.where(valid[..., None], lum[np.maximum(cr, 0)], 0.0).sum(axis=1)   # (F, 2)
    if mode == "FRONT":
        side = np.zeros(len(cr), np.int8)
    else:
        brightest = side_lum.max(axis=1)
        typical = float(brightest[brightest > 0].mean()) if (brightest > 0).any() else 0.0
        side = ((side_lum[:, 0] < _AUTO_FLIP_RATIO * side_lum[:, 1])
                & (side_lum[:, 0] < _AUTO_FLIP_RATIO * typical)).astype(np.int8)
        if hidden is not None:
            side[hidden] = 0
    chosen = np.take_along_axis(cr, side[:, None, None].astype(np.int64).repeat(4, 1), axis=2)[..., 0]
    corner = np.where(valid[..., None], radiance[np.maximum(chosen, 0)], 0.0)
    return corner, side


#: Warn about objects whose faces are smaller than this many ray offsets.
_OFFSET_WARNING = 10.0


def _small_next_to_the_offset(scene, tol):
    """Warnings for objects too small for the scene's ray offset (a 10 km emitter over a 1 m
    room): rays start ``tol.ray_offset`` × the diagonal off their surfaces, so shadows of things
    closer than that to a surface are lost."""
    offset = tol.ray_offset * scene.diagonal
    geo = scene.geometry
    _, area = geo.face_normals_and_areas()
    size = np.sqrt(area)
    small = np.bincount(geo.face_object, size < _OFFSET_WARNING * offset,
                        minlength=len(geo.object_names))
    total = np.bincount(geo.face_object, minlength=len(geo.object_names))
    names = [geo.object_names[i] for i in np.flatnonzero((small > 0) & (small * 2 >= total))]
    if not names:
        return []
    listing = ", ".join(f"'{n}'" for n in names[:5]) + (" …" if len(names) > 5 else "")
    return [f"{listing}: faces smaller than {_OFFSET_WARNING:.0f} × the ray offset "
            f"({offset:.3g} m, from the scene's {scene.diagonal:.3g} m size): shadows and contact "
            "light within that distance of a surface are lost; bake large and small parts "
            "separately"]


def coincident_faces(geo, diagonal, tol=TOLERANCES):
    """Faces whose corners coincide with an earlier face's (the same floor modelled twice).

    Two copies of one surface would each reflect the light the other receives — a room would
    get the floor's light twice — so only the first takes part; the others show its result.

    Returns
    -------
    dup : (d,) int64 — the later faces
    orig : (d,) int64 — the first face of each
    corner : (d, 4) int64 — for each corner of a dup, the orig's corner at the same place
    flipped : (d,) bool — the dup's normal points the other way
    """
    F = geo.n_faces
    if F < 2:
        return (np.zeros(0, np.int64),) * 2 + (np.zeros((0, 4), np.int64), np.zeros(0, bool))
    c = geo.corners()
    nv = np.where(geo.faces[:, 3] >= 0, 4, 3)
    q = np.round(c / (tol.coincident_corner * diagonal)).astype(np.int64)
    q = np.where((np.arange(4)[None, :] < nv[:, None])[..., None], q, np.iinfo(np.int64).max)
    # Each face's corners sorted lexicographically → a key independent of order and winding.
    point = np.ascontiguousarray(q).view([("x", np.int64), ("y", np.int64), ("z", np.int64)])
    keys = np.sort(point.reshape(F, 4), axis=1).view(np.int64).reshape(F, 12)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    dup = np.flatnonzero(first[inverse] != np.arange(F))
    orig = first[inverse[dup]]
    corner = np.zeros((len(dup), 4), np.int64)
    for k in range(4):
        same = (q[orig] == q[dup][:, k:k + 1]).all(axis=2)        # (d, 4)
        corner[:, k] = np.argmax(same, axis=1)
    n, _ = geo.face_normals_and_areas()
    flipped = np.einsum("ij,ij->i", n[dup], n[orig]) < 0
    return dup, orig, corner, flipped


def _drop_coincident(scene, coincident):
    """The scene without the later copies of coincident faces, and a warning naming them."""
    dup, orig, _, _ = coincident
    if not len(dup):
        return scene, []
    geo = scene.geometry
    names = geo.object_names
    pairs = sorted({(names[geo.face_object[a]], names[geo.face_object[b]]) for a, b in zip(dup, orig)})
    listing = ", ".join(f"'{a}' on '{b}'" if a != b else f"'{a}' on itself" for a, b in pairs)
    keep = np.ones(geo.n_faces, bool)
    keep[dup] = False
    return (replace(scene, geometry=geo.subset(keep)),
            [f"{len(dup)} face(s) coincide with other faces ({listing}): only one copy of each "
             "takes part in the lighting, the others show its result"])


def _show_coincident(full, coincident, cr, radiance, corner, side, mode):
    """Corner radiance and sides for every face of ``full``: the coincident copies show the
    result of the face that took part (its other side where they face opposite ways).

    Returns (corner (F, 4, 3), side (F,), face_map (F,), face_flip (F,)) for :class:`BakeResult`.
    """
    dup, orig, dup_corner, dup_flip = coincident
    F = full.geometry.n_faces
    keep = np.ones(F, bool)
    keep[dup] = False
    face_map = np.cumsum(keep) - 1
    face_map[dup] = face_map[orig]
    face_flip = np.zeros(F, bool)
    face_flip[dup] = dup_flip
    full_corner = np.zeros((F, 4, 3))
    full_corner[keep] = corner
    full_side = np.zeros(F, np.int8)
    full_side[keep] = side
    o = face_map[dup]
    shown = side[o] if mode == "AUTO" else dup_flip.astype(np.int8)
    recv = cr[o[:, None], dup_corner, shown.astype(np.int64)[:, None]]   # (d, 4)
    valid = (full.geometry.faces[dup] >= 0) & (recv >= 0)
    full_corner[dup] = np.where(valid[..., None], radiance[np.maximum(recv, 0)], 0.0)
    full_side[dup] = shown ^ dup_flip
    return full_corner, full_side, face_map, face_flip


def _direct(scene, h, caster, settings, tol, receivers=None, salt=1):
    """(n, l) irradiance per unit power of each Blender light at ``receivers`` of ``h`` (default:
    all): colour-free, so a relight only multiplies it by the lights' new powers."""
    idx = np.arange(h.n_receivers) if receivers is None else np.asarray(receivers, np.int64)
    if not len(scene.lights):
        return np.zeros((len(idx), 0))
    rng = np.random.default_rng(settings.seed + salt)
    caster = glazed(caster, getattr(caster, "glass_caster", None))
    return direct_irradiance(scene.lights, h.receiver_point[idx], h.receiver_normal[idx], caster,
                             tol.ray_offset * h.diagonal, settings.light_samples, rng,
                             far=10.0 * h.diagonal, per_light=True,
                             world_samples=settings.world_samples,
                             environment=scene.environment)


#: Settings a relight may change: they steer the solve, not the geometry-dependent work.
RELIGHT_FREE = frozenset({"unshot_threshold", "max_shots", "max_seconds", "shots_per_step",
                          "ambient", "overshoot", "strict", "side_output"})
#: Light fields a relight may change (colour × strength); the rest place and shape the light.
_LIGHT_FREE = frozenset({"names", "power"})


def geometry_key(scene: Scene, settings: BakeSettings) -> str:
    """A hash of everything the geometry-dependent work of a bake depends on: the faces, their
    material slots, the lights' placement and shape, and every setting but :data:`RELIGHT_FREE`.
    Equal keys: a bake may reuse the other's hierarchy, Embree scene, direct-light visibility and
    form factors, and only re-solve."""
    import hashlib
    digest = hashlib.sha1()
    geo = scene.geometry
    for a in (geo.vertices, geo.faces, geo.face_material, geo.face_object):
        arr = np.ascontiguousarray(a)
        digest.update(str(arr.shape).encode() + arr.dtype.str.encode())
        digest.update(arr.tobytes())
    # Material colours, emission and transmission are left out: the solve reads them from the
    # scene, and nothing geometric depends on them (rows for newly emitting patches are made
    # when first needed).
    lights = scene.lights
    for name in sorted(lights.__dataclass_fields__):
        if name in _LIGHT_FREE:
            continue
        arr = np.ascontiguousarray(getattr(lights, name))
        digest.update(name.encode() + arr.tobytes())
    if scene.environment is not None:     # its strength may change; its image may not
        digest.update(np.ascontiguousarray(scene.environment.pixels).tobytes())
    glass = getattr(scene, "glass", None)
    if glass is not None:                 # panes shade the direct light the cache holds
        for arr in (glass.triangles, glass.colour, glass.ior, glass.sheet):
            digest.update(np.ascontiguousarray(arr).tobytes())
    for name in sorted(BakeSettings.__dataclass_fields__):
        if name not in RELIGHT_FREE:
            digest.update(f"{name}={getattr(settings, name)!r};".encode())
    return digest.hexdigest()


class BakeCache:
    """The geometry-dependent work of a bake, kept for relighting: the validated scene, the final
    (refined) hierarchy, the Embree scene, every receiver's direct light per unit power of each
    light, and the form-factor store. A bake of a scene with the same :func:`geometry_key`
    re-solves with it — new colours and light strengths, the same visibility. Holds native
    memory and threads: :meth:`close` it (a newer cache replaces it)."""

    def __init__(self, key, hierarchy, caster, rows, unit_direct, element_size, patch_size,
                 imprinted):
        self.key = key
        #: The faces' cut (:mod:`core.imprint`) the hierarchy was built on. Kept, not redone: it
        #: depends on which faces emit, which a relight may change.
        self.imprinted = imprinted
        self.hierarchy = hierarchy
        self.caster = caster
        self.rows = rows
        self.unit_direct = unit_direct
        self.element_size = element_size
        self.patch_size = patch_size

    def matches(self, scene, settings):
        return self.caster is not None and geometry_key(scene, settings) == self.key

    def close(self):
        if self.rows is not None:
            self.rows.close()
        if self.caster is not None:
            self.caster.close()
        self.caster = self.rows = None


def _split_mask(h, radiance, settings):
    """Side-0 elements to split: corners' luminance differs by more than the relative threshold
    of the brightest corner and the absolute floor (a fraction of the scene's mean), on either
    side; largest differences first within the element budget."""
    lum = radiance @ LUMINANCE
    E0 = h.n_elements // 2
    nv = h.element_nverts
    corner = lum[h.element_vertices]
    corner = np.where(np.arange(4)[None, :] < nv[:, None], corner, corner[:, :1])
    spread = corner.max(axis=1) - corner.min(axis=1)
    mean_e = corner.mean(axis=1)
    lit = mean_e > 0
    ref = (float((h.element_area[lit] * mean_e[lit]).sum() / h.element_area[lit].sum())
           if lit.any() else 0.0)
    want = (spread > settings.subdivision_threshold * corner.max(axis=1)) & \
           (spread > settings.subdivision_floor * ref) & (spread > 0)
    want = want[:E0] | want[E0:]
    score = np.maximum(spread[:E0], spread[E0:]) / max(ref, 1e-300)
    want &= h.leaves.level < min(settings.max_depth, h.grid.depth)
    room = (settings.element_budget - E0) // 3
    idx = np.flatnonzero(want)
    if len(idx) > room:
        idx = idx[np.argsort(-score[idx], kind="stable")[:max(room, 0)]]
    out = np.zeros(E0, bool)
    out[idx] = True
    return out


#: An element is split before the solve while it is more than this many times as large as the
#: gap between it and a surface facing it (the ceiling above a luminaire's housing 1 cm under
#: it): light enters such a slot at its rims and dies within a few gaps of them, and a coarse
#: element's corners — all on the rims — spread the rims' light over its dark middle (the
#: office's ceiling there: 0.04 against Cycles' 0.001, 35 × too bright at 80 corners; with a
#: ratio of 4, three levels there) …
_SLOT_RATIO = 8.0
#: … unless the gap is under this fraction of the element (a block standing on the floor:
#: the contact lines have their own treatment, and the covered floor is never seen).
_SLOT_CONTACT = 1e-3
#: At most this many levels (each halves an element's edges): a third took the office's slot
#: corners closer still, but added 16 000 elements to the floor plan (+11 s there).
_SLOT_LEVELS = 2


def _side0_corners(h):
    """The side-0 elements' corners (E0, 4, 3) — a triangle's 4th repeats its first — and
    centres (E0, 3)."""
    E0 = h.n_elements // 2
    nv = h.element_nverts[:E0]
    pos = h.receiver_position[h.element_vertices[:E0]]
    pos = np.where((np.arange(4)[None, :] < nv[:, None])[..., None], pos, pos[:, :1])
    centre = np.where((nv == 4)[:, None], pos.mean(axis=1), pos[:, :3].mean(axis=1))
    return pos, centre


def _slot_mask(h, caster, tris, tol):
    """Side-0 elements (E0,) bool to split: their front side faces the front side of another
    surface across a gap narrower than their size / :data:`_SLOT_RATIO` — probed by one ray
    along the normal from the centre and from halfway to each corner. Inner sides of closed
    objects (back sides) never count; elements at the grid's depth neither."""
    E0 = h.n_elements // 2
    pos, centre = _side0_corners(h)
    normal = h.receiver_normal[h.element_vertices[:E0, 0]]
    probes = np.concatenate([centre[:, None], 0.5 * (centre[:, None] + pos)], axis=1)  # (E0, 5, 3)
    offset = tol.ray_offset * h.diagonal
    org = (probes + normal[:, None] * offset).reshape(-1, 3)
    dirs = np.repeat(normal, 5, axis=0)
    prim, t = caster.intersect(org, dirs)          # ``tris``: the caster's triangles
    hit = prim >= 0
    n_hit = np.zeros((len(prim), 3))
    tri = tris[prim[hit]]
    n_hit[hit] = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    facing = hit & (np.einsum("ij,ij->i", n_hit, dirs) < 0)
    gap = np.where(facing, t, np.inf).reshape(E0, 5).min(axis=1)
    size = np.sqrt(h.element_area[:E0])
    return (gap * _SLOT_RATIO < size) & (gap > _SLOT_CONTACT * size) & \
        (h.leaves.level < h.grid.depth)


#: An element is split before the solve while it is larger than this share of its distance to
#: a point or spot light's centre: the light's irradiance there (cos θ / d²) bulges between the
#: corners far more than a linear interpolation follows — the inside of a lamp shade 16 cm
#: around its bulb, 12 cm elements: 8 % under the light between two rings of corners, and what
#: the shade sends into the room with it (the office, ray gathering at 64 samples, seeds 0 / 1:
#: 2.39 / 2.24 % off Cycles → 2.26 / 2.19 %; at 16, 2.59 / 2.33 → 2.43 / 2.33 %; 0.3 or 0.4
#: split more and measured no better) …
_LIGHT_NEAR_RATIO = 0.5
#: … at most this many levels (the office's shade needs one).
_LIGHT_NEAR_LEVELS = 2


def _light_near_mask(h, lights):
    """Side-0 elements (E0,) bool to split: larger than :data:`_LIGHT_NEAR_RATIO` × their
    centre's distance to the nearest point or spot light (by its centre, less its radius);
    elements at the grid's depth never."""
    E0 = h.n_elements // 2
    near = np.isin(lights.kind, (POINT, SPOT))
    if not near.any():
        return np.zeros(E0, bool)
    _, centre = _side0_corners(h)
    d = np.full(E0, np.inf)
    for c, r in zip(lights.position[near], lights.radius[near]):
        d = np.minimum(d, np.linalg.norm(centre - c, axis=1) - r)
    size = np.sqrt(h.element_area[:E0])
    return (size > _LIGHT_NEAR_RATIO * np.maximum(d, 0.0)) & (h.leaves.level < h.grid.depth)


def _scatter_direct(h, receivers, e_direct):
    """Exitant radiance at ``receivers`` from their direct irradiance alone (both sides)."""
    full = np.zeros((h.n_receivers, 3))
    full[receivers] = e_direct / np.pi
    return scatter(h, full)[receivers]


def _carry(ref, old_values, new_values_at_new):
    """Values on a refined hierarchy: old receivers keep theirs, new ones get ``new_values_at_new``
    (or, when None, the interpolation from the old elements)."""
    old = ref.old_receiver
    out = np.zeros((len(old),) + old_values.shape[1:])
    keep = old >= 0
    out[keep] = old_values[old[keep]]
    if new_values_at_new is None:
        new_values_at_new = np.einsum("nk,nkc->nc", ref.interp_weights, old_values[ref.interp_receivers])
    out[ref.new_receivers] = new_values_at_new
    return out


def _energy_dict(energy):
    """The energy balance as plain data."""
    if energy is None:
        return {}
    return {"emitted_w": energy.emitted, "absorbed_w": energy.absorbed,
            "escaped_w": energy.escaped, "discretization_w": energy.discretization,
            "unshot_w": energy.unshot, "balance_error": energy.error}


def auto_sizes(scene: Scene, settings: BakeSettings):
    """Element and patch size in scene units: the settings', or derived from the scene size."""
    element = settings.element_size or scene.diagonal / 20.0
    patch = settings.patch_size or 2.0 * element
    return float(element), float(max(patch, element))


@dataclass(frozen=True)
class Preview:
    """A partial result between steps of a bake, for live display: what
    :attr:`BakeResult.corner_radiance` would be if the bake stopped now (shot light plus the
    ambient term for what is still unshot).

    Attributes
    ----------
    scene : Scene — the validated scene (faces as :attr:`BakeResult.scene`)
    corner_radiance : (F, 4, 3) float64
    face_side : (F,) int8
    unshot_fraction : float or None — None before the solve's first step (the emitters and the
        direct light only)
    """

    scene: Scene
    corner_radiance: np.ndarray
    face_side: np.ndarray
    unshot_fraction: Optional[float]


def _shown(full, coincident, imp, h, L, mode):
    """(scene, corner (F, 4, 3), side (F,), face_map, face_flip) for every face of ``full`` from
    receiver radiance ``L`` on ``h`` (built from ``full`` without its coincident copies, cut
    into the pieces of ``imp``)."""
    cr = imp.corner_receiver(h)
    corner, side = _choose_sides(cr, L, mode, imp.hidden_face)
    if not len(coincident[0]):
        return full, corner, side, None, None
    corner, side, face_map, face_flip = _show_coincident(full, coincident, cr, L, corner, side, mode)
    return full, corner, side, face_map, face_flip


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
    return drive(bake_steps(scene, settings, tol), progress, should_cancel)


def bake_steps(scene: Scene, settings: BakeSettings = BakeSettings(), tol=TOLERANCES,
               cache: Optional["BakeCache"] = None, keep_cache: bool = False):
    """:func:`bake_scene` in steps (see :mod:`radiosity_baker.core.steps`); returns the
    :class:`BakeResult`.

    ``cache``: a :class:`BakeCache` of an earlier bake; when it :meth:`~BakeCache.matches` this
    scene and settings (only colours, light strengths or solve settings changed) the bake is a
    *relight*: it skips the hierarchy, Embree scene, direct-light rays and the form factors the
    cache holds and only re-solves. ``keep_cache``: return the bake's own cache in
    :attr:`BakeResult.cache` (the caller closes it) instead of closing its Embree scene.

    Each ``next()`` does a bounded piece of work — validation and the hierarchy, the direct
    light, one shooting step (or sweep), one subdivision level — and yields a :class:`Step`;
    solve steps carry their unshot fraction and a :class:`Preview`. Closing the generator stops
    the bake; bad input raises :class:`RadiosityError` from the first ``next()``.
    """
    seconds = {}
    warnings = list(scene.warnings)
    done = [0.0]

    def step(fraction, message, **kw):
        # Never backwards: overshooting can raise the unshot power for a step.
        done[0] = max(done[0], min(1.0, float(fraction)))
        return Step(done[0], message, **kw)

    def preview(hh, radiance, unshot):
        # A Preview of the receiver radiance ``radiance()`` on hierarchy ``hh``, made on call.
        def make():
            sc, corner, side, _, _ = _shown(full, coincident, imp, hh, radiance(),
                                            settings.side_output)
            return Preview(sc, corner, side, unshot)
        return make

    def monotone(steps, hh=None):
        # The inner computation's steps with the bake's never-decreasing fraction; a solver's
        # (R, 3) previews on ``hh`` become Previews.
        def bake_step(s):
            shown = (preview(hh, s.preview, s.unshot_fraction)
                     if hh is not None and s.preview is not None else None)
            return step(s.fraction, s.message, unshot_fraction=s.unshot_fraction, preview=shown)
        return mapped(steps, bake_step)

    t = time.perf_counter()
    key = geometry_key(scene, settings) if (cache is not None or keep_cache) else None
    relight = cache is not None and cache.caster is not None and cache.key == key
    scene, more = validate(scene, settings.skip_degenerate, tol)
    warnings += more
    if settings.auto_portals:
        # Holes in planar surfaces under world light become portals (core.portals).
        lights, _ = with_openings(scene.lights, scene.geometry, scene.diagonal,
                                  auto_sizes(scene, settings)[0] ** 2)
        scene = replace(scene, lights=lights)
    full = scene
    coincident = coincident_faces(scene.geometry, scene.diagonal, tol)
    scene, more = _drop_coincident(scene, coincident)
    warnings += more
    warnings += _small_next_to_the_offset(scene, tol)
    element_size, patch_size = auto_sizes(scene, settings)
    if not relight:
        check_memory(scene.geometry, element_size, settings.visibility_samples)
    # Faces pressed against each other (a lamp on a wall, a housing on the ceiling) are cut along
    # each other's outlines, so the light trapped between them stays there (core.imprint); a
    # relight keeps the cut its hierarchy was built on, with this scene's materials and lights.
    if relight:
        imp = replace(cache.imprinted, scene=replace(scene, geometry=cache.imprinted.scene.geometry))
    else:
        imp = imprint(scene, element_size, tol, settings.threads)
    scene = imp.scene
    if relight:
        # A relight: the cached hierarchy with this scene's colours, the cached direct light
        # times the lights' new powers, the cached form factors; only the solve runs.
        h = with_materials(cache.hierarchy, scene)
        E_direct = light_irradiance(cache.unit_direct, scene.lights)
        seconds["hierarchy"] = time.perf_counter() - t
        yield step(0.05, f"relighting {h.n_patches // 2} patches, {h.n_elements // 2} elements")
        rays0 = cache.caster.rays_cast
        t = time.perf_counter()
        sol = yield from monotone(scaled(solve_steps(
            h, E_direct, cache.caster, settings, tol, rows=cache.rows,
            unit_direct=cache.unit_direct.sum(axis=1), lights=scene.lights,
            environment=scene.environment), 0.05, 0.95), hh=h)
        seconds["form_factors"] = sol.seconds_form_factors
        seconds["solve"] = time.perf_counter() - t - sol.seconds_form_factors
        result = _finish(full, coincident, imp, h, sol, sol.receiver_radiance, sol.gathered, settings,
                         warnings, seconds, cache.caster.rays_cast - rays0, cache.element_size,
                         cache.patch_size, E_direct, cache, relit=True)
        yield step(1.0, "done")
        return result
    h = build_hierarchy(scene, element_size, patch_size, tol, depth=settings.max_depth)
    seconds["hierarchy"] = time.perf_counter() - t
    yield step(0.01, f"{h.n_patches // 2} patches, {h.n_elements // 2} elements")

    t = time.perf_counter()
    tris, _ = h.grid.triangles()
    caster = RayCaster(tris, settings.threads)
    caster.glass_caster = glass_caster(scene, settings.threads)
    seconds["embree"] = time.perf_counter() - t
    # The cache holds the hierarchy the solve ran on; outputs that refine after the solve
    # (element outputs) are not relit from it.
    keep = keep_cache and not settings.element_output
    # Narrow slots (_SLOT_RATIO): refined by the geometry alone, before any light.
    for _ in range(min(settings.max_depth, _SLOT_LEVELS)):
        split = _slot_mask(h, caster, tris, tol)
        if not split.any():
            break
        h = refine(scene, h, split, tol).hierarchy
    # Close to a point or spot light (_LIGHT_NEAR_RATIO): refined by the lights' placement alone.
    for _ in range(min(settings.max_depth, _LIGHT_NEAR_LEVELS)):
        split = _light_near_mask(h, scene.lights)
        if not split.any():
            break
        h = refine(scene, h, split, tol).hierarchy
    rows = form_factor_rows(h, caster, settings, tol) if keep else None
    new_cache = None

    try:
        t = time.perf_counter()
        U = _direct(scene, h, caster, settings, tol)
        E_direct = light_irradiance(U, scene.lights)
        yield step(0.02, "direct light")
        # Adaptive subdivision, first by the first bounce of light (Blender lights, and one shot
        # of every emitting patch — cheap: only emitters shoot, only new vertices are lit again):
        # elements across which it changes fast (a shadow edge, the hot spot on a ceiling next
        # to a lamp) are split before the solve, so that they shoot the right power.
        # Outputs that show elements use the whole first bounce, every level; a colour attribute
        # on the input mesh uses one level from Blender lights only (a sun patch's edge must not
        # smear into the indirect light; emitters' hot spots measured no gain there, at 1.5× the
        # time on the Cornell box).
        emits = bool((h.receiver_emission > 0).any()) and settings.element_output

        def first_bounce(hh, receivers, e_direct, lo, hi):
            if not emits:
                return hh.receiver_emission[receivers] + _scatter_direct(hh, receivers, e_direct)
            return (yield from monotone(scaled(
                gather_steps(hh, hh.receiver_emission, receivers, e_direct, caster, settings,
                             tol=tol), lo, hi)))

        if settings.max_depth and (len(scene.lights) or emits):
            lit = yield from first_bounce(h, np.arange(h.n_receivers), E_direct, 0.02, 0.03)
            levels = settings.max_depth if settings.element_output else 1
            for level in range(levels):
                split = _split_mask(h, lit, settings)
                if not split.any():
                    break
                ref = refine(scene, h, split, tol)
                h = ref.hierarchy
                new = ref.new_receivers
                U = _carry(ref, U, _direct(scene, h, caster, settings, tol, new, salt=2 + len(new)))
                E_direct = light_irradiance(U, scene.lights)
                if rows is not None:
                    rows.close()
                    rows = form_factor_rows(h, caster, settings, tol)
                lo = 0.03 + 0.02 * level / levels
                lit = _carry(ref, lit, (yield from first_bounce(h, new, E_direct[new], lo,
                                                                lo + 0.02 / levels)))
                yield step(lo + 0.02 / levels, f"subdivided by the direct light: "
                           f"{h.n_elements // 2} elements")
        seconds["direct"] = time.perf_counter() - t
        yield step(0.05, f"{h.n_patches // 2} patches, {h.n_elements // 2} elements; direct "
                   "light done")

        t = time.perf_counter()
        sol = yield from monotone(scaled(solve_steps(h, E_direct, caster, settings, tol, rows=rows,
                                                     unit_direct=U.sum(axis=1),
                                                     lights=scene.lights,
                                                     environment=scene.environment),
                              0.05, 0.9), hh=h)
        if rows is not None:
            new_cache = BakeCache(key, h, caster, rows, U, element_size, patch_size, imp)
        seconds["form_factors"] = sol.seconds_form_factors
        seconds["solve"] = time.perf_counter() - t - sol.seconds_form_factors

        # Then by the solved radiance (Cohen et al. 1986): split where it changes fast — indirect
        # shadows, contact lines — and let only the new vertices gather from every patch.
        t = time.perf_counter()
        L = sol.receiver_radiance
        reached = sol.gathered
        levels = settings.max_depth if settings.element_output else 0
        for level in range(levels):
            split = _split_mask(h, L, settings)
            if not split.any():
                break
            ref = refine(scene, h, split, tol)
            h = ref.hierarchy
            new = ref.new_receivers
            U = _carry(ref, U, _direct(scene, h, caster, settings, tol, new, salt=3 + level))
            E_direct = light_irradiance(U, scene.lights)
            L = _carry(ref, L, None)
            reached = _carry(ref, reached[:, None].astype(np.float64), None)[:, 0] > 0
            lo = 0.9 + 0.1 * level / levels
            L[new] = yield from monotone(scaled(
                gather_steps(h, L, new, E_direct[new], caster, settings, ambient=sol.ambient,
                             reached=reached, tol=tol), lo, lo + 0.1 / levels))
            reached[new] = L[new].max(axis=1) > 0
            yield step(lo + 0.1 / levels, f"subdivided: {h.n_elements // 2} elements",
                       unshot_fraction=sol.unshot_fraction,
                       preview=preview(h, lambda L=L: L, sol.unshot_fraction))
        seconds["subdivide"] = time.perf_counter() - t
        rays = caster.rays_cast
        result = _finish(full, coincident, imp, h, sol, L, reached, settings, warnings, seconds, rays,
                         element_size, patch_size, E_direct, new_cache)
    except BaseException:
        if new_cache is not None:
            new_cache.close()
        elif rows is not None:
            rows.close()
        raise
    finally:
        if new_cache is None:
            caster.close()
    yield step(1.0, "done")
    return result


def _finish(full, coincident, imp, h, sol, L, reached, settings, warnings, seconds, rays, element_size,
            patch_size, E_direct, cache, relit=False):
    """The checks, the shown corner radiance and the report of a solved bake → BakeResult."""
    sol = replace(sol, receiver_radiance=L, gathered=reached)
    if sol.energy is not None and sol.energy.error > 1e-3:
        # A bookkeeping failure, not bad input: power appeared or vanished in the solve.
        raise FloatingPointError(f"Energy balance off by {sol.energy.error:.2e} of the emitted "
                                 "power; nothing was written")
    if sol.energy is not None and sol.energy.emitted > 0 and \
            sol.energy.discretization > _LOSS_WARNING * sol.energy.emitted:
        warnings.append(f"{sol.energy.discretization / sol.energy.emitted:.0%} of the emitted light "
                        "fell between receivers (a bright spot on coarse elements, usually next to "
                        "a lamp) and is missing from the result: use a smaller Element Size or a "
                        "greater Split Depth. Where it falls inside a closed object (the back of "
                        "an emitting panel in a luminaire's housing) or between a lamp and the "
                        "surface it is pressed against, nobody sees it")
    if sol.unshot_fraction > settings.unshot_threshold:
        warnings.append(f"Stopped at the shot/time limit with {sol.unshot_fraction:.1%} of the power "
                        f"unshot (target {settings.unshot_threshold:.1%})")
    between = _lit_between_corners(h, sol.receiver_radiance, imp.scene.geometry)
    t = time.perf_counter()
    scene, corner, side, face_map, face_flip = _shown(full, coincident, imp, h, sol.receiver_radiance,
                                                      settings.side_output)
    seconds["output"] = time.perf_counter() - t
    if not np.isfinite(corner).all():  # never write NaN: this is a bug, not bad input
        raise FloatingPointError("Non-finite radiance computed; nothing was written")
    rep = BakeReport(seconds=seconds, patches=h.n_patches, elements=h.n_elements,
                     receivers=h.n_receivers, shots=sol.shots, rays=rays,
                     unshot_fraction=sol.unshot_fraction, element_size=element_size,
                     patch_size=patch_size, warnings=tuple(warnings),
                     escaped_fraction=sol.escaped_fraction, rays_skipped=sol.rays_skipped,
                     element_levels=tuple(int(x) for x in np.bincount(h.leaves.level.astype(np.int64))),
                     solver=sol.solver, iterations=sol.steps, error_estimate=sol.error_estimate,
                     energy=_energy_dict(sol.energy), relit=relit)
    log.info("bake: %s", rep.summary())
    return BakeResult(scene, h, sol, corner, side, rep, face_map, face_flip, E_direct, cache,
                      imprint=None if imp.n_cut == 0 and not imp.hidden.any() else imp,
                      lit_between_corners=between)
