"""The one settings object that flows through a bake."""
from dataclasses import dataclass, fields, replace
from typing import Optional

from .errors import InvalidSettingsError

#: Values accepted by :attr:`BakeSettings.side_output`.
SIDE_OUTPUT_MODES = ("AUTO", "FRONT")
#: Values accepted by :attr:`BakeSettings.form_factor_method`.
FORM_FACTOR_METHODS = ("HYBRID", "HEMICUBE", "MONTE_CARLO")
#: Values accepted by :attr:`BakeSettings.solver`.
SOLVERS = ("AUTO", "PROGRESSIVE", "GAUSS_SEIDEL", "JACOBI", "RAY_GATHER")


@dataclass(frozen=True)
class BakeSettings:
    """Everything a bake needs to know, in scene units (Blender metres) and Cycles' conventions.

    Attributes
    ----------
    element_size : float or None
        Largest element edge, in scene units. ``None`` picks the scene diagonal / 20.
    patch_size : float or None
        Largest shooting patch edge, in scene units. ``None`` picks 2 × element size.
    visibility_samples : int
        Shadow rays per receiver and shooting patch of full patch size (smaller patches use fewer,
        never less than 1); stratified over the patch.
    light_samples : int
        Shadow rays per receiver and Blender light with a size (area lights, soft point/spot/sun),
        per emitting patch, and per window portal.
    world_samples : int
        Cosine-weighted rays per receiver for the World's light from directions outside every
        portal (openings nobody marked, the outside of a building); noise ∝ 1/√n where a receiver
        sees the sky through a small opening: mark windows with portals instead.
    auto_portals : bool
        Under world light, make every hole found in a planar surface (a window cut in a wall) a
        portal, unless the scene has portals of its own (:mod:`core.portals`).
    unshot_threshold : float
        Stop shooting when unshot power falls below this fraction of the power first emitted
        (mesh emission plus first reflection of Blender lights). Ray gathering sweeps to a
        tenth of it (its sweeps cost no rays).
    max_shots : int
        Hard limit on patches shot (the gathering solvers count a sweep as every patch shot once;
        RAY_GATHER as at most 1000 shots).
    max_seconds : float
        Hard limit on the solve's wall time.
    shots_per_step : int
        Patches shot together in one step (one batched Embree call for their visibility).
    ambient : bool
        Add Cohen's ambient term for the energy still unshot when the solve stops.
    side_output : str
        ``"FRONT"``: each face shows the side its normal points to, as Cycles' bake does;
        ``"AUTO"``: the same, except faces whose front side is unlit while the back side is lit
        (a floor with flipped normals in a closed room) show their back side.
    max_depth : int
        Quadtree levels an element may be split below its base size where the light changes fast
        (each level halves its edges); 0 keeps the uniform mesh of ``element_size``.
    subdivision_threshold : float
        Split an element when the luminance of its corners differs by more than this fraction of
        its brightest corner…
    subdivision_floor : float
        …and by more than this fraction of the scene's mean exitant luminance (so dark corners,
        where a large relative difference is invisible, do not over-refine).
    element_budget : int
        Most elements (per side) adaptive subdivision may create; the largest differences are
        split first.
    element_output : bool
        The output shows elements (refined copies, lightmaps): adaptive subdivision runs fully
        (before the solve from the first bounce, after it from the solved radiance). Attribute
        output on the input mesh shows only the input corners: there only one level is split
        before the solve, where Blender lights change fast (a sun patch's edge).
    form_factor_method : str
        ``"HYBRID"`` (analytic point-to-polygon form factor × ray-cast visibility, Baum et al.
        1989), ``"HEMICUBE"`` (Cohen & Greenberg 1985, rays through the cells of a hemicube at
        each shooting patch) or ``"MONTE_CARLO"`` (stratified point-to-area sampling of the
        shooting patch).
    hemicube_resolution : int
        Cells along the top face of a hemicube (``"HEMICUBE"`` only); even.
    solver : str
        ``"PROGRESSIVE"`` (shooting, Cohen et al. 1988: cost follows the patches, memory the
        cached rows), ``"GAUSS_SEIDEL"`` or ``"JACOBI"`` (gathering with the full receiver ×
        receiver matrix), ``"RAY_GATHER"`` (emitters shoot once with the analytic rows, then
        Jacobi sweeps through a sparse table of ``16 × visibility_samples`` cosine rays cast once
        from every receiver: cost and memory linear in the scene), or ``"AUTO"``: Gauss-Seidel
        where that matrix fits ``matrix_budget_mb``, ray gathering otherwise.
    matrix_budget_mb : float
        Memory the full-matrix solvers may use (8 bytes × receivers²).
    overshoot : bool
        Progressive refinement shoots, with each patch's unshot light, the light it is expected to
        receive later (its albedo × the ambient radiance of all unshot power; Feda & Purgathofer
        1992): bright interiors reach a given unshot fraction in far fewer shots.
    skip_degenerate : bool
        Skip zero-area faces (with a warning) instead of refusing the bake.
    form_factor_cache_mb : float
        Memory allowed for caching form-factor rows for re-shooting.
    seed : int
        Seed for the stratified jitter; bakes are deterministic.
    strict : bool
        Assert invariants (non-negative, finite form factors, unshot power never rising).
    threads : int
        Worker threads for ray casting (embreex releases the GIL). 0 = all cores.
    lightmap_density : float
        Lightmap texels per metre (scene unit) of surface.
    lightmap_padding : int
        Texels between lightmap charts (filled by dilation, so bilinear filtering and mip-maps
        never fetch the background).
    lightmap_supersampling : int
        Sample points per texel, jittered over its footprint (Cycles' bake anti-aliases the same
        way); a texel's shadow rays are shared among them.
    lightmap_samples : int
        Shadow rays per texel and light (Blender lights with a size, emitting patches), shared
        among the texel's sample points: penumbrae get this many levels, and noise ∝ 1/√n.
    lightmap_content : str
        ``"RADIANCE"``: each texel holds the exitant radiance of its surface, what Cycles' COMBINED
        bake shows; ``"IRRADIANCE"``: the light arriving (irradiance / π), without the surface's
        colour or emission, for a "lightmap × albedo" material that keeps texture detail sharp.
    lightmap_max_size : int
        Largest lightmap side in texels; a bake that needs more is refused with the density that
        fits.
    """

    element_size: Optional[float] = None
    patch_size: Optional[float] = None
    visibility_samples: int = 16
    light_samples: int = 16
    world_samples: int = 256
    auto_portals: bool = True
    unshot_threshold: float = 0.01
    max_shots: int = 100000
    max_seconds: float = 600.0
    shots_per_step: int = 16
    ambient: bool = True
    side_output: str = "AUTO"
    max_depth: int = 3
    subdivision_threshold: float = 0.4
    subdivision_floor: float = 0.05
    element_budget: int = 200000
    element_output: bool = False
    form_factor_method: str = "HYBRID"
    hemicube_resolution: int = 64
    solver: str = "AUTO"
    matrix_budget_mb: float = 256.0
    overshoot: bool = True
    skip_degenerate: bool = False
    form_factor_cache_mb: float = 512.0
    seed: int = 0
    strict: bool = False
    threads: int = 0
    lightmap_density: float = 32.0
    lightmap_padding: int = 2
    lightmap_supersampling: int = 4
    lightmap_samples: int = 64
    lightmap_content: str = "RADIANCE"
    lightmap_max_size: int = 8192

    def __post_init__(self):
        def bad(name, why):
            raise InvalidSettingsError(f"Setting '{name}' = {getattr(self, name)!r}: {why}")

        for name in ("element_size", "patch_size"):
            value = getattr(self, name)
            if value is not None and not (value > 0 and value < float("inf")):
                bad(name, "must be a positive length (or None for automatic)")
        for name in ("visibility_samples", "light_samples", "world_samples", "max_shots",
                     "shots_per_step"):
            if int(getattr(self, name)) < 1:
                bad(name, "must be at least 1")
        if not (0.0 < self.unshot_threshold < 1.0):
            bad("unshot_threshold", "must lie between 0 and 1 (a fraction of emitted power)")
        if not self.max_seconds > 0:
            bad("max_seconds", "must be positive")
        if self.side_output not in SIDE_OUTPUT_MODES:
            bad("side_output", f"must be one of {', '.join(SIDE_OUTPUT_MODES)}")
        if not 0 <= self.max_depth <= 6:
            bad("max_depth", "must lie between 0 and 6")
        if not self.subdivision_threshold > 0:
            bad("subdivision_threshold", "must be positive")
        if not self.subdivision_floor >= 0:
            bad("subdivision_floor", "must be zero or positive")
        if int(self.element_budget) < 1:
            bad("element_budget", "must be at least 1")
        if self.form_factor_method not in FORM_FACTOR_METHODS:
            bad("form_factor_method", f"must be one of {', '.join(FORM_FACTOR_METHODS)}")
        if self.hemicube_resolution < 2 or self.hemicube_resolution % 2:
            bad("hemicube_resolution", "must be an even number of at least 2")
        if self.solver not in SOLVERS:
            bad("solver", f"must be one of {', '.join(SOLVERS)}")
        if not self.matrix_budget_mb >= 0:
            bad("matrix_budget_mb", "must be zero or positive")
        if self.threads < 0:
            bad("threads", "must be 0 (all cores) or positive")
        if not (self.lightmap_density > 0 and self.lightmap_density < float("inf")):
            bad("lightmap_density", "must be a positive number of texels per metre")
        if int(self.lightmap_padding) < 1:
            bad("lightmap_padding", "must be at least 1 texel")
        if int(self.lightmap_supersampling) < 1:
            bad("lightmap_supersampling", "must be at least 1")
        if self.lightmap_content not in ("RADIANCE", "IRRADIANCE"):
            bad("lightmap_content", "must be RADIANCE or IRRADIANCE")
        if int(self.lightmap_samples) < 1:
            bad("lightmap_samples", "must be at least 1")
        if not 16 <= int(self.lightmap_max_size) <= 65536:
            bad("lightmap_max_size", "must lie between 16 and 65536 texels")

    @classmethod
    def from_kwargs(cls, **kwargs) -> "BakeSettings":
        """Build settings from keyword arguments, refusing unknown names with a clear message."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(kwargs) - known)
        if unknown:
            raise InvalidSettingsError(
                f"Unknown setting(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        return cls(**kwargs)

    def with_(self, **changes) -> "BakeSettings":
        """A copy with some fields changed."""
        return replace(self, **changes)


#: Quality presets: name → (label, description, the BakeSettings fields they set). Element size
#: and outputs are the scene's business and are never changed by a preset.
PRESETS = {
    "PREVIEW": ("Preview", "seconds: coarse subdivision, few samples, stops at 5 % unshot",
                dict(unshot_threshold=0.05, max_depth=1, light_samples=8, visibility_samples=4,
                     world_samples=64,
                     lightmap_density=16.0, lightmap_samples=16, lightmap_supersampling=1)),
    "MEDIUM": ("Medium", "the defaults: subdivision depth 3, stops at 1 % unshot",
               dict(unshot_threshold=0.01, max_depth=3, light_samples=16, visibility_samples=16,
                    world_samples=256,
                    lightmap_density=32.0, lightmap_samples=64, lightmap_supersampling=4)),
    "HIGH": ("High", "finer shadows and less noise: depth 4, stops at 0.3 % unshot",
             dict(unshot_threshold=0.003, max_depth=4, light_samples=64, visibility_samples=32,
                  world_samples=1024,
                  lightmap_density=64.0, lightmap_samples=128, lightmap_supersampling=4)),
    "PRODUCTION": ("Production", "final bakes: depth 5, stops at 0.1 % unshot, many samples",
                   dict(unshot_threshold=0.001, max_depth=5, light_samples=256,
                        visibility_samples=64, world_samples=4096, lightmap_density=128.0,
                        lightmap_samples=256,
                        lightmap_supersampling=8)),
}


def preset_settings(name: str, **changes) -> BakeSettings:
    """The settings of preset ``name`` (see :data:`PRESETS`), with ``changes`` applied on top."""
    key = str(name).upper()
    if key not in PRESETS:
        raise InvalidSettingsError(f"Unknown preset {name!r}; one of {', '.join(PRESETS)}")
    return BakeSettings.from_kwargs(**dict(PRESETS[key][2], **changes))
