"""The exported scene: struct-of-arrays numpy, world space, scene units (Blender metres).

Nothing here knows Blender; the adapter in ``operators/`` fills these from the depsgraph and the
CLI, the tests and the benchmarks may build them directly.
"""
from dataclasses import dataclass, field, replace
from typing import Optional, Tuple

import numpy as np

from .errors import InvalidGeometryError, NoLightError
from .tolerances import TOLERANCES, Tolerances

#: Coordinates beyond this magnitude (scene units) are refused like NaN and inf. Why: Blender
#: clamps an infinite location, scale or vertex coordinate to FLT_MAX (3.4e38) instead of storing
#: inf, and Embree works in float32, where squared distances overflow beyond ~1.8e19.
MAX_COORDINATE = 1e18
#: float32 unit roundoff. Why: Blender stores vertex coordinates in float32, so a face whose
#: corners are collinear is stored a few roundoffs (relative to its distance from the scene's
#: centre) away from collinear and passes an area test; narrower than 8 of them it is degenerate.
_FLOAT32_ROUNDOFF = 2.0 ** -24

# Light kinds and area shapes (codes in :class:`Lights`).
POINT, SPOT, SUN, AREA, WORLD = 0, 1, 2, 3, 4
LIGHT_KIND_NAMES = ("POINT", "SPOT", "SUN", "AREA", "WORLD")
SQUARE, RECTANGLE, DISK, ELLIPSE = 0, 1, 2, 3
AREA_SHAPE_NAMES = ("SQUARE", "RECTANGLE", "DISK", "ELLIPSE")


@dataclass(frozen=True)
class Geometry:
    """Polygons of every exported mesh, quads kept as quads, n-gons triangulated.

    Attributes
    ----------
    vertices : (v, 3) float64
        World-space positions.
    faces : (f, 4) int64
        Vertex indices per face, counter-clockwise around the face normal; triangles have ``-1``
        in the last column.
    face_object : (f,) int32
        Index into ``object_names`` of the object each face came from.
    face_material : (f,) int32
        Index into the material table.
    face_loops : (f, 4) int64
        For each corner, the loop (face corner) index in its object's mesh, so results can be
        written back; ``-1`` where ``faces`` is ``-1``.
    object_names : tuple of str
        Names of the exported objects, for messages and write-back.
    face_uv : (f, 4, 2) float64 or None
        UV of every corner in the UV map its material's texture reads (zeros elsewhere); None
        when no material is textured.
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_object: np.ndarray
    face_material: np.ndarray
    face_loops: np.ndarray
    object_names: Tuple[str, ...]
    face_uv: Optional[np.ndarray] = None

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    @property
    def is_quad(self) -> np.ndarray:
        """(f,) bool: True for quads, False for triangles."""
        return self.faces[:, 3] >= 0

    def corners(self) -> np.ndarray:
        """(f, 4, 3) float64 corner positions; a triangle's 4th corner repeats its first."""
        idx = np.where(self.faces >= 0, self.faces, self.faces[:, :1])
        return self.vertices[idx]

    def face_normals_and_areas(self):
        """Newell normals and areas.

        Returns
        -------
        normals : (f, 3) float64 unit normals (zero where the face is degenerate)
        areas : (f,) float64
        """
        c = self.corners()
        nxt = np.roll(c, -1, axis=1)
        n = 0.5 * np.cross(c, nxt).sum(axis=1)
        area = np.linalg.norm(n, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            unit = np.where(area[:, None] > 0, n / np.maximum(area, 1e-300)[:, None], 0.0)
        return unit, area

    def subset(self, keep: np.ndarray) -> "Geometry":
        """The same geometry with only the faces where ``keep`` is True."""
        return Geometry(self.vertices, self.faces[keep], self.face_object[keep],
                        self.face_material[keep], self.face_loops[keep], self.object_names,
                        None if self.face_uv is None else self.face_uv[keep])


@dataclass(frozen=True)
class Materials:
    """The material table; row ``i`` is the material of faces with ``face_material == i``.

    Attributes
    ----------
    names : tuple of str
    reflectance : (m, 3) float64
        Diffuse reflectance (albedo) per RGB band, in [0, 1).
    emission : (m, 3) float64
        Emitted radiance per RGB band (W m⁻² sr⁻¹ in Blender's units: an Emission shader of
        strength S and colour c emits c·S from both sides).
    transmittance : (m, 3) float64
        Diffuse transmittance per band (Translucent BSDF): the part of the light arriving on one
        side that leaves from the other; ``reflectance + transmittance < 1``. Zeros if omitted.
    textures : tuple of (AlbedoTexture or None) per material, or None
        Images driving the diffuse colour (see :mod:`core.textures`); ``reflectance`` is then
        the material's mean reflectance.
    """

    names: Tuple[str, ...]
    reflectance: np.ndarray
    emission: np.ndarray
    transmittance: Optional[np.ndarray] = None
    textures: Optional[Tuple] = None

    def __post_init__(self):
        if self.transmittance is None:
            object.__setattr__(self, "transmittance", np.zeros_like(np.asarray(self.reflectance, np.float64)))


@dataclass(frozen=True)
class Lights:
    """Blender lights as struct-of-arrays, world space.

    Attributes
    ----------
    names : tuple of str
    kind : (l,) int8 — ``POINT``, ``SPOT``, ``SUN``, ``AREA`` or ``WORLD`` (the World's uniform
        background at infinity: ``power`` is its radiance, colour × strength; at most one)
    position : (l, 3) float64
    direction : (l, 3) float64 — unit emission axis (the light's local −Z in world space)
    axis_u, axis_v : (l, 3) float64 — world vectors of the light's local X and Y, including the
        object's scale (an area light's edges are ``size_u · axis_u`` and ``size_v · axis_v``)
    power : (l, 3) float64 — colour × strength: Watts for point, spot and area lights,
        irradiance (W/m²) for sun lights
    radius : (l,) float64 — soft size of point and spot lights; angular diameter (radians) of suns
    spot_size : (l,) float64 — full cone angle (radians)
    spot_blend : (l,) float64 — 0..1
    shape : (l,) int8 — area shape code
    size_u, size_v : (l,) float64 — area light size along local X and Y
    soft_falloff : (l,) float64 — 1 where a point/spot with a radius uses Blender's "soft
        falloff" (a disc facing the receiver: ``E = I cosθ / (d² + r²)``), 0 for a sphere
    portal : (l,) float64 — 1 for an area light marked as a portal (Cycles' *Portal*): it emits
        nothing itself; the world's light through its opening is sampled on it (from its −Z side)
    band : (l,) float64 — for the WORLD lights of an environment map (:class:`Environment`),
        1, 2 or 3: the RGB band each carries (its ``power`` is the strength in that band); 0
        for every other light
    """

    names: Tuple[str, ...] = ()
    kind: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8))
    position: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    direction: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    axis_u: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    axis_v: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    power: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    radius: np.ndarray = field(default_factory=lambda: np.zeros(0))
    spot_size: np.ndarray = field(default_factory=lambda: np.zeros(0))
    spot_blend: np.ndarray = field(default_factory=lambda: np.zeros(0))
    shape: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8))
    size_u: np.ndarray = field(default_factory=lambda: np.zeros(0))
    size_v: np.ndarray = field(default_factory=lambda: np.zeros(0))
    soft_falloff: np.ndarray = field(default_factory=lambda: np.zeros(0))
    portal: np.ndarray = field(default_factory=lambda: np.zeros(0))
    band: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __len__(self) -> int:
        return len(self.names)

    def subset(self, idx) -> "Lights":
        """The lights at indices ``idx`` (in that order)."""
        idx = np.asarray(idx, np.int64)
        return replace(self, names=tuple(self.names[i] for i in idx),
                       **{name: getattr(self, name)[idx] for name in Lights.__dataclass_fields__
                          if name != "names"})

    @staticmethod
    def concat(items) -> "Lights":
        """Stack single lights (each a dict of this class's fields, scalars or 3-vectors)."""
        items = list(items)
        if not items:
            return Lights()
        cols = {}
        for name in Lights.__dataclass_fields__:
            if name == "names":
                continue
            vector = name in ("position", "direction", "axis_u", "axis_v", "power")
            cols[name] = np.array([it.get(name, np.zeros(3) if vector else 0.0) for it in items],
                                  dtype=np.float64)
        cols["kind"] = cols["kind"].astype(np.int8)
        cols["shape"] = cols["shape"].astype(np.int8)
        return Lights(names=tuple(it["names"] for it in items), **cols)


@dataclass(frozen=True)
class Environment:
    """The World's background as an equirectangular radiance map (an Environment Texture).

    Attributes
    ----------
    name : str — the image's name
    pixels : (H, W, 3) float32 — linear radiance per unit strength; row 0 at the bottom
        (Blender's pixel order), Cycles' mapping of a world direction d:
        ``u = ½ − atan2(d_y, d_x) / 2π``, ``v = 1 − acos(d_z) / π``
    """

    name: str
    pixels: np.ndarray

    def radiance(self, d):
        """(k, 3) the map's radiance seen along unit directions ``d`` (k, 3) (nearest pixel)."""
        H, W = self.pixels.shape[:2]
        u = 0.5 - np.arctan2(d[:, 1], d[:, 0]) / (2 * np.pi)
        v = 1.0 - np.arccos(np.clip(d[:, 2], -1.0, 1.0)) / np.pi
        x = np.floor(u * W).astype(np.int64) % W
        y = np.clip(np.floor(v * H).astype(np.int64), 0, H - 1)
        return self.pixels[y, x].astype(np.float64)


@dataclass(frozen=True)
class Scene:
    """Everything the engine needs from the exported scene."""

    geometry: Geometry
    materials: Materials
    lights: Lights = field(default_factory=Lights)
    #: Messages collected by the exporter (unreadable materials, unsupported features).
    warnings: Tuple[str, ...] = ()
    #: The World's environment map, when its background is one (its WORLD lights carry the
    #: strength per band).
    environment: Optional[Environment] = None
    #: Thin clear glass panes (core.glass): not part of the radiosity geometry; light to the
    #: lamps and the sky passes them less their Fresnel reflection.
    glass: Optional[object] = None

    @property
    def diagonal(self) -> float:
        v = self.geometry.vertices[np.unique(self.geometry.faces[self.geometry.faces >= 0])]
        if len(v) == 0:
            return 1.0
        d = float(np.linalg.norm(v.max(0) - v.min(0)))
        return d if d > 0 else 1.0


def split_warped_quads(geo: Geometry, tol: Tolerances = TOLERANCES) -> Geometry:
    """Split quads that are not planar (within ``tol.max_quad_warp`` of their size) into two
    triangles along the 0–2 diagonal, the split Embree also traces.

    Why: patches must be planar; a warped quad's corners sit off its plane by more than the ray
    offset, so its receivers would see through the surface (a warped wall lit itself).
    """
    quad = geo.is_quad
    if not quad.any():
        return geo
    c = geo.corners()
    n = np.cross(c[:, 2] - c[:, 0], c[:, 3] - c[:, 1])
    nn = np.linalg.norm(n, axis=1)
    size = np.maximum(np.linalg.norm(c[:, 2] - c[:, 0], axis=1), np.linalg.norm(c[:, 3] - c[:, 1], axis=1))
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = n / nn[:, None]
        # Distance of the corners from the mean plane, relative to the quad's size.
        d = np.abs(np.einsum("fkj,fj->fk", c - c.mean(axis=1, keepdims=True), unit)).max(axis=1)
        warped = quad & (nn > 0) & (d > tol.max_quad_warp * size)
    if not warped.any():
        return geo
    w = np.flatnonzero(warped)
    keep = np.flatnonzero(~warped)
    pad = -np.ones((len(w), 1), np.int64)
    t1 = np.concatenate([geo.faces[w][:, [0, 1, 2]], pad], axis=1)
    t2 = np.concatenate([geo.faces[w][:, [0, 2, 3]], pad], axis=1)
    l1 = np.concatenate([geo.face_loops[w][:, [0, 1, 2]], pad], axis=1)
    l2 = np.concatenate([geo.face_loops[w][:, [0, 2, 3]], pad], axis=1)
    order = np.concatenate([keep, w, w])
    uv = None
    if geo.face_uv is not None:
        zero = np.zeros((len(w), 1, 2))
        uv = np.concatenate([geo.face_uv[keep],
                             np.concatenate([geo.face_uv[w][:, [0, 1, 2]], zero], axis=1),
                             np.concatenate([geo.face_uv[w][:, [0, 2, 3]], zero], axis=1)])
    return Geometry(geo.vertices, np.concatenate([geo.faces[keep], t1, t2]),
                    geo.face_object[order], geo.face_material[order],
                    np.concatenate([geo.face_loops[keep], l1, l2]), geo.object_names, uv)


def validate(scene: Scene, skip_degenerate: bool = False, tol: Tolerances = TOLERANCES):
    """Check the scene before any work; raise a :class:`RadiosityError` naming what is wrong.

    Returns
    -------
    scene : Scene
        The scene, with degenerate faces dropped when ``skip_degenerate`` is set.
    warnings : list of str
    """
    geo = scene.geometry
    warnings = []
    names = geo.object_names
    if geo.n_faces == 0:
        raise InvalidGeometryError("Nothing to bake: no visible, render-enabled mesh object with faces")

    # NaN / inf positions (or Blender's FLT_MAX stand-in for inf), named per object.
    with np.errstate(invalid="ignore"):
        corner_ok = (np.abs(geo.corners()) <= MAX_COORDINATE).all(axis=(1, 2))
    if not corner_ok.all():
        bad = np.unique(geo.face_object[~corner_ok])
        raise InvalidGeometryError(
            "Object(s) " + ", ".join(f"'{names[i]}'" for i in bad) +
            " have vertices with NaN or infinite coordinates (check the object's transform and "
            "modifiers); nothing was baked")
    for arr, what in ((scene.materials.reflectance, "reflectance"),
                      (scene.materials.emission, "emission"),
                      (scene.materials.transmittance, "transmittance")):
        finite = np.isfinite(arr).all(axis=1)
        if not finite.all():
            bad = [scene.materials.names[i] for i in np.flatnonzero(~finite)]
            raise InvalidGeometryError(
                f"Material(s) {', '.join(repr(b) for b in bad)} have a non-finite {what}")
    mats = scene.materials
    negative = ((mats.reflectance < 0) | (mats.emission < 0) | (mats.transmittance < 0)).any(axis=1)
    if negative.any():
        bad = [mats.names[i] for i in np.flatnonzero(negative)]
        raise InvalidGeometryError(
            f"Material(s) {', '.join(repr(b) for b in bad)} have a negative reflectance, "
            "transmittance or emission in some colour band; nothing was baked")
    # ρ + τ ≥ 1 scatters at least all the light a surface receives: the solve would not converge.
    over = (mats.reflectance + mats.transmittance >= 1).any(axis=1)
    if over.any():
        bad = [mats.names[i] for i in np.flatnonzero(over)]
        raise InvalidGeometryError(
            f"Material(s) {', '.join(repr(b) for b in bad)} have reflectance + transmittance ≥ 1 "
            "in some colour band (they would scatter all the light they receive or more); lower "
            "their colours; nothing was baked")
    if len(scene.lights):
        L = scene.lights
        with np.errstate(invalid="ignore"):
            vectors = np.concatenate([L.position, L.direction, L.axis_u, L.axis_v], axis=1)
            light_ok = ((np.abs(vectors) <= MAX_COORDINATE).all(axis=1)
                        & np.isfinite(L.power).all(axis=1))
        if not light_ok.all():
            bad = [L.names[i] for i in np.flatnonzero(~light_ok)]
            raise InvalidGeometryError(
                f"Light(s) {', '.join(repr(b) for b in bad)} have a NaN or infinite location, "
                "rotation, scale or power (check the object's transform); nothing was baked")
        negative = (L.power < 0).any(axis=1)
        if negative.any():
            bad = [L.names[i] for i in np.flatnonzero(negative)]
            raise InvalidGeometryError(
                f"Light(s) {', '.join(repr(b) for b in bad)} have a negative power (Cycles "
                "subtracts such light; a radiosity bake cannot): set their power ≥ 0; nothing "
                "was baked")

    diag = scene.diagonal
    _, area = geo.face_normals_and_areas()
    degenerate = area <= tol.min_face_area * diag * diag
    # Faces narrower than float32 can resolve (collinear corners stored in float32): width is
    # 2·area over the longest edge or diagonal, resolution is relative to the distance from the
    # scene's centre (where the coordinates Embree sees are float32 too).
    c = geo.corners()
    used = geo.vertices[np.unique(geo.faces[geo.faces >= 0])]
    centre = 0.5 * (used.min(axis=0) + used.max(axis=0))
    span = np.max([np.linalg.norm(c[:, a] - c[:, b], axis=1)
                   for a, b in ((0, 1), (1, 2), (2, 3), (3, 0), (0, 2), (1, 3))], axis=0)
    reach = np.maximum(np.linalg.norm(c - centre, axis=-1).max(axis=1), span)
    degenerate |= 2.0 * area <= 8.0 * _FLOAT32_ROUNDOFF * reach * span
    if degenerate.any():
        per_obj = np.bincount(geo.face_object[degenerate], minlength=len(names))
        listing = ", ".join(f"'{names[i]}' ({per_obj[i]} face{'s' if per_obj[i] > 1 else ''})"
                            for i in np.flatnonzero(per_obj))
        if not skip_degenerate:
            raise InvalidGeometryError(
                f"Zero-area faces in {listing}: merge by distance or delete them, or enable "
                "'Skip degenerate faces'; nothing was baked")
        warnings.append(f"Skipped zero-area faces in {listing}")
        geo = geo.subset(~degenerate)
        scene = replace(scene, geometry=geo)

    split = split_warped_quads(scene.geometry, tol)
    if split is not scene.geometry:
        scene = replace(scene, geometry=split)
        geo = split
    mats = scene.materials
    emits = (mats.emission[geo.face_material] > 0).any()
    lights_emit = len(scene.lights) and (scene.lights.power > 0).any()
    if not emits and not lights_emit:
        raise NoLightError(
            "Nothing emits light: add a light, or a material with Emission (strength > 0) on a "
            "baked object; nothing was baked")
    return scene, warnings
