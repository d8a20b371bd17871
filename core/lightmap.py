"""Lightmap atlases: xatlas UVs, texel rasterisation and dilation (no Blender here).

The pieces a lightmap bake is built from:

* :func:`unwrap` — a lightmap UV atlas for triangle meshes with xatlas, at a texel density in
  texels per metre with padding between charts (several meshes may share one atlas);
* :func:`rasterize` — every texel centre a triangle covers, with its barycentric coordinates, so
  a texel's world position and normal are interpolated from its triangle;
* :func:`dilate` — spreading covered texels into the padding around them, so bilinear
  filtering and mip-maps near a chart's border do not fetch the (black) background;
* :func:`bake_lightmaps` — the light of every texel from a finished :class:`BakeResult`:
  direct light (Blender lights and emitting surfaces) gathered per texel with shadow rays, so
  shadows are as sharp as the texels, plus the indirect light interpolated from the radiosity
  solution's final gather.

Pixel coordinates: ``uv × (width, height)``; texel ``(x, y)`` covers ``[x, x+1) × [y, y+1)`` and
its centre is ``(x + ½, y + ½)``, as Blender samples images.
"""
from dataclasses import dataclass
import time
from typing import Callable, List, Optional, Sequence

import numpy as np

from .errors import InvalidGeometryError, InvalidSettingsError
from .formfactor import (move_toward, point_polygon_form_factor, sample_polygons,
                         stratified_unit_square)
from .glass import glass_caster, glazed
from .lights import direct_irradiance
from .raycast import RayCaster
from .solver import gather_steps
from .steps import Step, drive, in_background, scaled
from .textures import albedo_at
from .tolerances import TOLERANCES

#: Charts are cut when their boundary is longer than this many texels. Why: xatlas' chart growth
#: is super-linear in chart size (blender-notes: a smooth 50k-triangle surface took 55 s as one
#: chart, 2.9 s with the boundary bounded).
_MAX_BOUNDARY_TEXELS = 2048.0
#: Texel centres closer than this (in pixels, barycentric scale) outside a triangle still count as
#: covered by it. Why: a centre exactly on a shared edge must belong to one of the two triangles,
#: and float32 UVs put it a hair outside both.
_EDGE_EPSILON = 1e-7
#: A texel claimed by a second triangle whose barycentrics all exceed this lies inside both:
#: the UVs overlap (not a centre on a shared edge).
_OVERLAP_MARGIN = 1e-3


@dataclass(frozen=True)
class Atlas:
    """A lightmap atlas of one or more triangle meshes.

    Attributes
    ----------
    width, height : int — texels
    uv : list of (T_m, 3, 2) float64 — per mesh, each triangle corner's UV in [0, 1] (the input
        triangles' order and corner order)
    texels_per_metre : float
    """

    width: int
    height: int
    uv: List[np.ndarray]
    texels_per_metre: float

    def pixels(self, mesh: int) -> np.ndarray:
        """(T, 3, 2) float64 pixel coordinates of a mesh's triangle corners."""
        return self.uv[mesh] * np.array([self.width, self.height], np.float64)


def unwrap(meshes: Sequence, texels_per_metre: float, padding: int = 2,
           max_size: int = 8192) -> Atlas:
    """One lightmap atlas for ``meshes`` [(vertices (V, 3) float64 in metres, triangles (T, 3)
    int64), …] at ``texels_per_metre``, with ``padding`` texels between charts.

    Raises
    ------
    InvalidSettingsError
        When the density is not positive, or the atlas would exceed ``max_size`` texels on a side
        (the message gives the density that fits).
    """
    import xatlas

    if not texels_per_metre > 0:
        raise InvalidSettingsError(f"Lightmap density {texels_per_metre!r} texels/m: must be positive")
    # Refuse before packing what cannot fit: the charts alone need Σ area × density² texels.
    area = 0.0
    for vertices, triangles in meshes:
        p = np.asarray(vertices, np.float64)[np.asarray(triangles, np.int64)]
        area += 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum()
    if np.sqrt(area) * texels_per_metre > max_size:
        raise InvalidSettingsError(
            f"A lightmap at {texels_per_metre:g} texels/m needs at least "
            f"{np.sqrt(area) * texels_per_metre:.0f} texels on a side (at most {max_size}): lower "
            f"the density to about {0.8 * max_size / np.sqrt(area):.3g} texels/m or bake fewer "
            "objects into one atlas")
    atlas = xatlas.Atlas()
    for vertices, triangles in meshes:
        # Centred before float32: xatlas works in float32, and world coordinates far from the
        # origin (a room on a site plan) round thin triangles to lines, the "bad geometry" its
        # author names as what crashes its chart building (jpcy/xatlas#30).
        v = np.asarray(vertices, np.float64)
        v = v - (0.5 * (v.min(axis=0) + v.max(axis=0)) if len(v) else 0.0)
        atlas.add_mesh(np.ascontiguousarray(v, np.float32),
                       np.ascontiguousarray(triangles, np.uint32))
    chart = xatlas.ChartOptions()
    chart.max_boundary_length = _MAX_BOUNDARY_TEXELS / texels_per_metre
    pack = xatlas.PackOptions()
    pack.texels_per_unit = float(texels_per_metre)
    pack.padding = int(padding)
    pack.bilinear = True
    atlas.generate(chart, pack)
    if atlas.atlas_count == 0 or min(atlas.width, atlas.height) <= 0:
        raise InvalidGeometryError(
            "xatlas could not unwrap these faces for a lightmap: they are too thin (slivers a "
            "micrometre wide, or lines): delete them or merge their vertices by distance; "
            "nothing was baked")
    if atlas.atlas_count != 1 or max(atlas.width, atlas.height) > max_size:
        side = max(atlas.width, atlas.height)
        raise InvalidSettingsError(
            f"A lightmap at {texels_per_metre:g} texels/m needs {side} texels on a side (at most "
            f"{max_size}): lower the density to about {texels_per_metre * max_size / side * 0.9:.3g} "
            "texels/m or bake fewer objects into one atlas")
    uvs = []
    for m in range(atlas.mesh_count):
        vmap, index, uv = atlas[m]
        uvs.append(uv.astype(np.float64)[index])
    return Atlas(int(atlas.width), int(atlas.height), uvs, float(texels_per_metre))


@dataclass(frozen=True)
class Texels:
    """Texel centres covered by triangles.

    Attributes
    ----------
    x, y : (n,) int64 — texel column and row
    triangle : (n,) int64 — the triangle covering the centre
    bary : (n, 3) float64 — the centre's barycentric coordinates in that triangle
    overlapping : int — texels whose centre lay well inside two triangles (overlapping UVs)
    """

    x: np.ndarray
    y: np.ndarray
    triangle: np.ndarray
    bary: np.ndarray
    overlapping: int = 0

    def mask(self, width: int, height: int) -> np.ndarray:
        """(height, width) bool: covered texels."""
        m = np.zeros((height, width), bool)
        m[self.y, self.x] = True
        return m

    def interpolate(self, corner_values: np.ndarray) -> np.ndarray:
        """(n, …) values at the texel centres from per-corner values (T, 3, …)."""
        v = corner_values[self.triangle]
        return np.einsum("nk,nk...->n...", self.bary, v)


def rasterize(pixels: np.ndarray, width: int, height: int, chunk: int = 1 << 22) -> Texels:
    """Texel centres inside triangles given in pixel coordinates ``pixels`` (T, 3, 2).

    A centre on a shared edge goes to one triangle only (the first that claims it); charts do not
    overlap, so every covered texel has exactly one triangle.
    """
    pixels = np.asarray(pixels, np.float64)
    T = len(pixels)
    lo = np.clip(np.floor(pixels.min(axis=1) - 0.5).astype(np.int64), 0, [width - 1, height - 1])
    hi = np.clip(np.ceil(pixels.max(axis=1) - 0.5).astype(np.int64), 0, [width - 1, height - 1])
    ext = hi - lo + 1                                              # (T, 2) bbox size in texels
    area = ext[:, 0] * ext[:, 1]
    order = np.argsort(area, kind="stable")
    xs, ys, ts, bs = [], [], [], []
    a = 0
    while a < T:
        # A chunk of triangles of similar bbox size, padded to the largest one.
        b = a + 1
        while b < T and area[order[b]] * (b - a + 1) <= chunk:
            b += 1
        tri = order[a:b]
        ew, eh = ext[tri, 0].max(), ext[tri, 1].max()
        gx, gy = np.meshgrid(np.arange(ew), np.arange(eh))
        px = lo[tri, 0][:, None] + gx.ravel()[None]               # (k, m)
        py = lo[tri, 1][:, None] + gy.ravel()[None]
        p = pixels[tri]
        cx, cy = px + 0.5, py + 0.5
        # Barycentrics of the centres.
        x0, y0 = p[:, 0, 0:1], p[:, 0, 1:2]
        e1x, e1y = p[:, 1, 0:1] - x0, p[:, 1, 1:2] - y0
        e2x, e2y = p[:, 2, 0:1] - x0, p[:, 2, 1:2] - y0
        det = e1x * e2y - e2x * e1y
        ok = np.abs(det) > 1e-20
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        dx, dy = cx - x0, cy - y0
        l1 = (dx * e2y - e2x * dy) * inv
        l2 = (e1x * dy - dx * e1y) * inv
        l0 = 1.0 - l1 - l2
        inside = ((l0 >= -_EDGE_EPSILON) & (l1 >= -_EDGE_EPSILON) & (l2 >= -_EDGE_EPSILON)
                  & ok & (px <= hi[tri, 0][:, None]) & (py <= hi[tri, 1][:, None]))
        k, m = np.nonzero(inside)
        xs.append(px[k, m])
        ys.append(py[k, m])
        ts.append(tri[k])
        bs.append(np.stack([l0[k, m], l1[k, m], l2[k, m]], axis=1))
        a = b
    if not xs:
        z = np.zeros(0, np.int64)
        return Texels(z, z, z, np.zeros((0, 3)))
    x, y, t, bary = np.concatenate(xs), np.concatenate(ys), np.concatenate(ts), np.concatenate(bs)
    # One triangle per texel: on a shared edge keep the triangle holding the centre most inside.
    key = y * width + x
    score = bary.min(axis=1)
    pick = np.lexsort((-score, key))
    first = np.ones(len(pick), bool)
    first[1:] = key[pick][1:] != key[pick][:-1]
    # Overlapping UVs: a later claim on the same texel from well inside another triangle.
    inside_both = ~first & (score[pick] > _OVERLAP_MARGIN)
    pick = pick[first]
    return Texels(x[pick], y[pick], t[pick], np.clip(bary[pick], 0.0, 1.0)
                  / np.clip(bary[pick], 0.0, 1.0).sum(axis=1, keepdims=True),
                  int(inside_both.sum()))


def dilate(image: np.ndarray, mask: np.ndarray, texels: int, fill_rest: bool = False) -> np.ndarray:
    """Spread covered texels (``mask``) ``texels`` rings outwards: each uncovered texel next to
    covered ones takes their mean (8-neighbourhood). Covered texels are unchanged. With
    ``fill_rest`` the background still left takes the mean of the covered texels, so that deep
    mip-map levels, which average whole blocks of the atlas, do not darken towards black.

    image : (H, W, C) float; mask : (H, W) bool. Returns a new (H, W, C) array.
    """
    out = np.array(image, np.float64, copy=True)
    filled = np.array(mask, bool, copy=True)
    H, W = filled.shape
    for _ in range(int(texels)):
        acc = np.zeros_like(out)
        cnt = np.zeros((H, W))
        pad_v = np.pad(out * filled[..., None], ((1, 1), (1, 1), (0, 0)))
        pad_m = np.pad(filled.astype(np.float64), 1)
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                if dx == 0 and dy == 0:
                    continue
                acc += pad_v[1 + dy:1 + dy + H, 1 + dx:1 + dx + W]
                cnt += pad_m[1 + dy:1 + dy + H, 1 + dx:1 + dx + W]
        grow = ~filled & (cnt > 0)
        if not grow.any():
            break
        out[grow] = acc[grow] / cnt[grow, None]
        filled |= grow
    if fill_rest and mask.any():
        out[~filled] = out[mask].mean(axis=0)
    return out


# --------------------------------------------------------------------------------------------
# Baking texels
# --------------------------------------------------------------------------------------------

#: Texels lit in one batch (bounds the memory of their rays: texels × sub-samples × samples).
_TEXEL_CHUNK = 1 << 15
#: Tangent probes per texel for samples lying behind a wall or inside an object.
_PROBES = 8
#: Probe length in texel sizes: the texel's footprint, corner to centre, and a little more.
_PROBE_REACH = 0.75


def face_triangles(geometry, faces):
    """Triangles of ``faces`` of a Geometry as (face (T,), corner (T, 3)): a quad gives its
    (0, 1, 2) and (0, 2, 3) halves, a triangle itself — the split Blender and Embree use."""
    faces = np.asarray(faces, np.int64)
    quad = geometry.faces[faces, 3] >= 0
    tri_face = np.concatenate([faces, faces[quad]])
    tri_corner = np.concatenate([np.tile([0, 1, 2], (len(faces), 1)),
                                 np.tile([0, 2, 3], (int(quad.sum()), 1))])
    order = np.argsort(tri_face, kind="stable")
    return tri_face[order], tri_corner[order]


@dataclass(frozen=True)
class LightmapTarget:
    """Triangles baked into one atlas image.

    Attributes
    ----------
    face : (T,) int64 — the face of the result's scene each triangle lies in
    corner : (T, 3) int64 — the face's corners (0–3) at the triangle's corners
    uv : (T, 3, 2) float64 — lightmap UV of each triangle corner, in [0, 1]
    width, height : int — texels
    """

    face: np.ndarray
    corner: np.ndarray
    uv: np.ndarray
    width: int
    height: int


def unwrap_objects(geometry, objects, settings, density_scale=None):
    """One xatlas atlas for the faces of ``objects`` (indices into ``geometry.object_names``).

    density_scale : (len(objects),) float or None — per-object multiplier of
        ``settings.lightmap_density`` (a per-object resolution override)

    Returns (LightmapTarget, tri_object (T,) int64 — the object of each triangle).
    """
    faces_l, corner_l, meshes, owner = [], [], [], []
    for j, k in enumerate(objects):
        faces = np.flatnonzero(geometry.face_object == k)
        face, corner = face_triangles(geometry, faces)
        vid = geometry.faces[face[:, None], corner]                          # (T, 3) global
        used, local = np.unique(vid, return_inverse=True)
        scale = 1.0 if density_scale is None else float(density_scale[j])
        meshes.append((geometry.vertices[used] * scale, local.reshape(-1, 3)))
        faces_l.append(face)
        corner_l.append(corner)
        owner.append(np.full(len(face), k, np.int64))
    try:
        atlas = unwrap(meshes, settings.lightmap_density, settings.lightmap_padding,
                       settings.lightmap_max_size)
    except InvalidGeometryError as exc:
        names = ", ".join(f"'{geometry.object_names[k]}'" for k in objects)
        raise InvalidGeometryError(f"Object(s) {names}: {exc}") from None
    target = LightmapTarget(np.concatenate(faces_l), np.concatenate(corner_l),
                            np.concatenate(atlas.uv), atlas.width, atlas.height)
    return target, np.concatenate(owner)


@dataclass(frozen=True)
class Lightmap:
    """One baked atlas image.

    Attributes
    ----------
    image : (H, W, 3) float32 — exitant radiance of the shown side (Cycles' COMBINED), or with
        ``lightmap_content = "IRRADIANCE"`` the arriving light (irradiance / π); dilated into the
        padding; row 0 is the bottom (v = 0), as Blender stores pixels
    mask : (H, W) bool — texels whose centre lies on a triangle (the rest is padding)
    moved : int — texels whose sample lay behind a wall or inside an object and was moved out
    overlapping : int — texels two triangles claimed (overlapping UVs: one of them is shown)
    seconds : float
    """

    image: np.ndarray
    mask: np.ndarray
    moved: int
    overlapping: int
    seconds: float


def _emitter_irradiance(h, points, normals, caster, offset, samples, rng):
    """(n, 3) irradiance at oriented points from the emitting patches, each visible part
    weighted by the analytic point-to-polygon form factor: E = π Le F × visible fraction."""
    E = np.zeros((len(points), 3))
    emitting = np.flatnonzero(h.patch_emission.max(axis=1) > 0)
    eps = TOLERANCES.plane_epsilon * h.diagonal
    origin = points + normals * offset
    rotation = rng.random((len(points), 2))
    for p in emitting:
        poly = h.patch_polygon[p]
        n_p = h.patch_normal[p]
        front = (points - poly[0]) @ n_p > eps
        behind = (poly @ normals.T).max(axis=0) - np.einsum("ij,ij->i", normals, points) > eps
        idx = np.flatnonzero(front & behind)
        if not len(idx):
            continue
        F = point_polygon_form_factor(points[idx], normals[idx],
                                      np.broadcast_to(poly, (len(idx),) + poly.shape))
        keep = F > 0
        idx, F = idx[keep], F[keep]
        if not len(idx):
            continue
        uv = (stratified_unit_square(samples, rng)[None] + rotation[idx][:, None]) % 1.0
        tgt = sample_polygons(np.broadcast_to(poly, (len(idx),) + poly.shape),
                              np.full(len(idx), bool(h.patch_is_quad[p])), uv)      # (k, s, 3)
        org = np.repeat(origin[idx], samples, axis=0)
        tgt = move_toward(tgt.reshape(-1, 3), org, offset)
        vis = caster.visible(org, tgt).reshape(len(idx), samples).mean(axis=1)
        E[idx] += (np.pi * F * vis)[:, None] * h.patch_emission[p][None, :]
    return E


def _point_irradiance(result, points, normals, caster, offset, samples, rng, rotation):
    """(n, 3) direct irradiance at oriented points: Blender lights and emitting surfaces."""
    scene, h = result.scene, result.hierarchy
    E = _emitter_irradiance(h, points, normals, caster, offset, samples, rng)
    if len(scene.lights):
        E += direct_irradiance(scene.lights, points, normals,
                               glazed(caster, getattr(caster, "glass_caster", None)), offset,
                               samples, rng,
                               far=10.0 * h.diagonal, rotation=rotation, world_samples=samples,
                               environment=scene.environment)
    return E


def indirect_radiance(result, caster, settings, should_cancel=None, tol=TOLERANCES):
    """(R, 3) the indirect part of every receiver's exitant radiance (light that bounced at
    least once before reaching it), which texels interpolate while their direct light is their
    own: the solution minus the receiver's emission and its first bounce — the Blender lights'
    irradiance exactly as the solve used it, and the emitting patches' light gathered with the
    solve's own form-factor rows (only emitters' rows: cheap)."""
    return drive(indirect_radiance_steps(result, caster, settings, tol), should_cancel=should_cancel)


def indirect_radiance_steps(result, caster, settings, tol=TOLERANCES):
    """:func:`indirect_radiance` in steps (one batch of emitting patches each)."""
    h = result.hierarchy
    E = result.direct_irradiance
    if E is None:
        E = np.zeros((h.n_receivers, 3))
    first = yield from gather_steps(h, h.receiver_emission, np.arange(h.n_receivers), E, caster,
                                    settings, reached=result.solution.gathered, tol=tol)
    return np.maximum(result.solution.receiver_radiance - first, 0.0)


def _subsample_offsets(k, rng):
    """(k, 2) stratified sub-texel offsets in [−½, ½)²."""
    return stratified_unit_square(k, rng) - 0.5


def _barycentric(pixels, points):
    """Barycentric coordinates (n, 3) of pixel-space ``points`` (n, 2) in triangles (n, 3, 2)."""
    p0 = pixels[:, 0]
    e1, e2 = pixels[:, 1] - p0, pixels[:, 2] - p0
    det = e1[:, 0] * e2[:, 1] - e2[:, 0] * e1[:, 1]
    det = np.where(np.abs(det) > 1e-30, det, 1e-30)
    d = points - p0
    l1 = (d[:, 0] * e2[:, 1] - e2[:, 0] * d[:, 1]) / det
    l2 = (e1[:, 0] * d[:, 1] - d[:, 0] * e1[:, 1]) / det
    return np.stack([1 - l1 - l2, l1, l2], axis=1)


def _into_triangle(bary):
    """Barycentrics outside the triangle mirrored back in (as Cycles' bake does with jitter
    that leaves the triangle)."""
    b = np.abs(bary)
    return b / np.maximum(b.sum(axis=1, keepdims=True), 1e-300)


def _indirect_at(result, face, points, normals, values, lit, caster, offset):
    """Per-receiver ``values`` interpolated at texel ``points`` over the corners of the element
    holding each, counting only corners light reached and the texel can see: a floor texel
    under a box standing on it must not take the light of element corners outside the box.
    Where a texel sees none of its element's corners, it keeps the reached corners' value if it
    is directly ``lit`` (a thin object across a coarse element), else gets none (enclosed)."""
    h = result.hierarchy
    side = result.shown_side(face)
    hface, _ = result.hierarchy_face(face, points)
    elem, w = h.locate_points(hface, points)
    corner = h.element_vertices[np.maximum(elem, 0) + side * (h.n_elements // 2)]   # (n, 4)
    reached = result.solution.gathered[corner]
    live = w * reached
    s = live.sum(axis=1, keepdims=True)
    w = np.where(s > 0, live / np.where(s > 0, s, 1.0), w)
    use = w > 0
    r, c = np.nonzero(use)
    org = points[r] + normals[r] * offset
    tgt = h.receiver_point[corner[r, c]] + h.receiver_normal[corner[r, c]] * offset
    seen = np.zeros_like(use)
    seen[r, c] = caster.visible(org, tgt)
    wv = w * seen
    sv = wv.sum(axis=1, keepdims=True)
    fallback = np.where(lit[:, None], w, 0.0)
    w = np.where(sv > 0, wv / np.where(sv > 0, sv, 1.0), fallback)
    out = np.einsum("kc,kcj->kj", w, values[corner])
    return np.where((elem >= 0)[:, None], out, 0.0)


def _move_out(caster, tri_normal, points, normals, tangent_u, reach, offset):
    """Sample points (n, 3) that lie behind a wall or inside an object, moved out.

    From each point, probes run along the surface in ``_PROBES`` directions for ``reach`` (n,);
    one that hits the back of a surface started where no light comes from (behind the wall,
    inside the box standing on the floor). The point then moves through that surface, to the
    nearest such hit, so the texel shows the light of the side the texel mostly lies on.

    Returns (points (n, 3), moved (n,) bool).
    """
    n = len(points)
    u = tangent_u
    v = np.cross(normals, u)
    ang = 2 * np.pi * (np.arange(_PROBES) + 0.5) / _PROBES
    dirs = (np.cos(ang)[None, :, None] * u[:, None, :] + np.sin(ang)[None, :, None] * v[:, None, :])
    org = np.repeat(points + normals * offset, _PROBES, axis=0)
    prim, t = caster.intersect(org, dirs.reshape(-1, 3))
    prim, t = prim.reshape(n, _PROBES), t.reshape(n, _PROBES)
    hit = (prim >= 0) & (t < reach[:, None])
    back = hit & (np.einsum("nkj,nkj->nk", dirs, tri_normal[np.maximum(prim, 0)]) > 0)
    moved = back.any(axis=1)
    if not moved.any():
        return points, moved
    tb = np.where(back, t, np.inf)
    k = np.argmin(tb, axis=1)
    sel = np.flatnonzero(moved)
    step = (tb[sel, k[sel]] + 2 * offset)[:, None] * dirs[sel, k[sel]]
    out = points.copy()
    out[sel] = points[sel] + step
    return out, moved


#: Seams are stitched between faces whose normals differ by less than this (a cylinder cut by a
#: chart seam); across sharper creases (a cube's edges) the two sides' light differs anyway.
_STITCH_COS = np.cos(np.radians(40.0))
#: Stitching sweeps, and how strongly covered texels are held to their own value (padding
#: texels are free).
_STITCH_SWEEPS = 48
_STITCH_HOLD = 0.05


def seam_edges(geometry, target, shown_side=None):
    """Edges where a surface runs on across a UV seam: triangles of ``target`` sharing a world
    edge (the same two vertices) whose UVs there differ, on faces whose normals (of the shown
    sides) differ by less than 40°.

    Returns (uv_a (s, 2, 2), uv_b (s, 2, 2)): each seam edge's end points in both charts.
    """
    face = np.asarray(target.face, np.int64)
    corner = np.asarray(target.corner, np.int64)
    vid = geometry.faces[face[:, None], corner]                                   # (T, 3)
    a_k, b_k = np.array([0, 1, 2]), np.array([1, 2, 0])
    va, vb = vid[:, a_k].ravel(), vid[:, b_k].ravel()
    tri = np.repeat(np.arange(len(face)), 3)
    ka, kb = np.tile(a_k, len(face)), np.tile(b_k, len(face))
    lo, hi = np.minimum(va, vb), np.maximum(va, vb)
    key = lo * (int(vid.max(initial=0)) + 1) + hi
    order = np.argsort(key, kind="stable")
    k = key[order]
    pair = np.flatnonzero(k[1:] == k[:-1])
    i, j = order[pair], order[pair + 1]
    if not len(i):
        return np.zeros((0, 2, 2)), np.zeros((0, 2, 2))
    uv = np.asarray(target.uv, np.float64)
    # End points in the same world order on both sides.
    same = va[i] == va[j]
    ua = np.stack([uv[tri[i], ka[i]], uv[tri[i], kb[i]]], axis=1)
    ub_fwd = np.stack([uv[tri[j], ka[j]], uv[tri[j], kb[j]]], axis=1)
    ub = np.where(same[:, None, None], ub_fwd, ub_fwd[:, ::-1])
    seam = np.abs(ua - ub).max(axis=(1, 2)) > 1e-6
    normal, _ = geometry.face_normals_and_areas()
    n = normal[face]
    if shown_side is not None:
        n = n * (1 - 2 * np.asarray(shown_side, np.float64))[:, None]
    smooth = np.einsum("ij,ij->i", n[tri[i]], n[tri[j]]) > _STITCH_COS
    keep = seam & smooth & (face[tri[i]] != face[tri[j]])
    return ua[keep], ub[keep]


def _bilinear_taps(uv, width, height):
    """Blender's linear image lookup at ``uv`` (n, 2): (texel index (n, 4), weights (n, 4))."""
    px = uv[:, 0] * width - 0.5
    py = uv[:, 1] * height - 0.5
    x0, y0 = np.floor(px).astype(np.int64), np.floor(py).astype(np.int64)
    fx, fy = px - x0, py - y0
    xs = np.clip(np.stack([x0, x0 + 1, x0, x0 + 1], axis=1), 0, width - 1)
    ys = np.clip(np.stack([y0, y0, y0 + 1, y0 + 1], axis=1), 0, height - 1)
    w = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], axis=1)
    return ys * width + xs, w


def stitch_seams(image, mask, uv_a, uv_b):
    """Make both sides of every seam show the same light under bilinear filtering.

    Points along each seam edge are looked up in both charts; a few relaxation sweeps move the
    texels under the lookups (the padding freely, covered texels held to their own value) until
    the two sides agree. image : (H, W, C); mask : (H, W) covered texels. Returns a new image.
    """
    H, W = mask.shape
    if not len(uv_a):
        return image
    length = np.maximum(np.linalg.norm((uv_a[:, 1] - uv_a[:, 0]) * [W, H], axis=1),
                        np.linalg.norm((uv_b[:, 1] - uv_b[:, 0]) * [W, H], axis=1))
    count = np.maximum(2, np.ceil(2 * length).astype(np.int64) + 1)
    e = np.repeat(np.arange(len(uv_a)), count)
    t = (np.arange(len(e)) - np.repeat(np.cumsum(count) - count, count) + 0.5) / np.repeat(count, count)
    t = t[:, None]
    pa = uv_a[e, 0] * (1 - t) + uv_a[e, 1] * t
    pb = uv_b[e, 0] * (1 - t) + uv_b[e, 1] * t
    ia, wa = _bilinear_taps(pa, W, H)
    ib, wb = _bilinear_taps(pb, W, H)
    flat = np.array(image, np.float64).reshape(H * W, -1)
    original = flat.copy()
    hold = np.where(mask.ravel(), _STITCH_HOLD, 0.0)[:, None]
    idx = np.concatenate([ia.ravel(), ib.ravel()])
    w_all = np.concatenate([wa.ravel(), wb.ravel()])
    na = np.maximum((wa ** 2).sum(axis=1, keepdims=True), 1e-12)
    nb = np.maximum((wb ** 2).sum(axis=1, keepdims=True), 1e-12)
    wsum = np.bincount(idx, w_all, minlength=len(flat))
    touched = wsum > 0
    for _ in range(_STITCH_SWEEPS):
        va = np.einsum("nk,nkc->nc", wa, flat[ia])
        vb = np.einsum("nk,nkc->nc", wb, flat[ib])
        mid = 0.5 * (va + vb)
        # Each lookup asks its texels to move by (target − value), weighted by their share.
        da = wa[..., None] * ((mid - va) / na)[:, None, :]
        db = wb[..., None] * ((mid - vb) / nb)[:, None, :]
        d_all = np.concatenate([da.reshape(-1, flat.shape[1]), db.reshape(-1, flat.shape[1])])
        acc = np.zeros_like(flat)
        np.add.at(acc, idx, d_all * w_all[:, None])
        step = np.where(touched[:, None], acc / np.maximum(wsum, 1e-12)[:, None], 0.0)
        flat = flat + 0.5 * step
        flat = flat - hold * (flat - original) * touched[:, None]
    return np.maximum(flat, 0.0).reshape(image.shape)


def bake_lightmaps(result, targets: Sequence[LightmapTarget], settings,
                   progress: Optional[Callable[[float, str], None]] = None,
                   should_cancel: Optional[Callable[[], bool]] = None,
                   tol=TOLERANCES) -> List[Lightmap]:
    """Light every texel of ``targets`` from a finished bake ``result`` (see
    :func:`bake_lightmaps_steps`). Raises BakeCancelled when ``should_cancel`` says so."""
    return drive(bake_lightmaps_steps(result, targets, settings, tol), progress, should_cancel)


def bake_lightmaps_steps(result, targets: Sequence[LightmapTarget], settings, tol=TOLERANCES):
    """Light every texel of ``targets`` from a finished bake ``result``.

    A texel's exitant radiance is the emission of its face, plus the reflection (and, on
    translucent faces, the transmission) of the direct light at its own sample points —
    Blender lights and emitting surfaces, with shadow rays, at ``settings.lightmap_supersampling``
    points jittered over the texel — plus the indirect light interpolated from the solution's
    final gather at the element corners. Samples behind a wall or inside an object are moved out
    first (see :func:`_move_out`).

    In steps (see :mod:`radiosity_baker.core.steps`): one chunk of texels per ``next()``.
    Returns one :class:`Lightmap` per target.
    """
    t0 = time.perf_counter()
    scene, h = result.scene, result.hierarchy
    tris, _ = h.grid.triangles()
    tri_n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    tri_n /= np.maximum(np.linalg.norm(tri_n, axis=1, keepdims=True), 1e-300)
    offset = tol.ray_offset * h.diagonal
    rng = np.random.default_rng(settings.seed + 11)
    geo = scene.geometry
    corners = geo.corners()
    normal, _ = geo.face_normals_and_areas()
    rho = scene.materials.reflectance[geo.face_material]
    tau = scene.materials.transmittance[geo.face_material]
    emission = scene.materials.emission[geo.face_material]
    nv = np.where(geo.faces[:, 3] >= 0, 4, 3)
    face_centre = corners.sum(axis=1) - np.where(nv == 3, 1, 0)[:, None] * corners[:, 0]
    face_centre /= nv[:, None]
    irradiance = settings.lightmap_content == "IRRADIANCE"
    k = int(settings.lightmap_supersampling)
    per_sample = max(1, -(-int(settings.lightmap_samples) // k))
    total = 0
    texel_sets = []
    for tgt in targets:
        px = np.asarray(tgt.uv, np.float64) * np.array([tgt.width, tgt.height], np.float64)
        texel_sets.append((px, rasterize(px, tgt.width, tgt.height)))
        total += len(texel_sets[-1][1].x)
    done = 0
    out = []
    caster = RayCaster(tris, settings.threads)
    caster.glass_caster = glass_caster(scene, settings.threads)
    try:
        yield Step(0.0, "lightmap: gathering the indirect light")
        L_ind = yield from scaled(indirect_radiance_steps(result, caster, settings, tol), 0.0, 0.1)
        textured = scene.materials.textures is not None and scene.geometry.face_uv is not None
        if textured:
            L_ind_rho = np.concatenate([L_ind, result.hierarchy.receiver_rho], axis=1)
        for tgt, (px, tex) in zip(targets, texel_sets):
            tface = np.asarray(tgt.face, np.int64)
            world = corners[tface[:, None], np.asarray(tgt.corner, np.int64)]      # (T, 3, 3)
            e1, e2 = world[:, 1] - world[:, 0], world[:, 2] - world[:, 0]
            w_area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)
            p1, p2 = px[:, 1] - px[:, 0], px[:, 2] - px[:, 0]
            t_area = 0.5 * np.abs(p1[:, 0] * p2[:, 1] - p1[:, 1] * p2[:, 0])
            texel_size = np.sqrt(w_area / np.maximum(t_area, 1e-300))
            n_tex = len(tex.x)
            radiance = np.zeros((n_tex, 3))
            hidden = np.zeros(n_tex, bool)
            moved_total = 0

            def light(a, b):
                """Light texels a:b (their radiance and hidden flags); returns how many
                were moved out. Runs on a worker thread: one chunk of an emitter-lit
                room at 128 texels/m took 1.6 s, too long for the UI in one piece."""
                tri = tex.triangle[a:b]
                face = tface[tri]
                side = result.shown_side(face)
                sign = (1 - 2 * side)[:, None].astype(np.float64)
                nrm = normal[face] * sign
                centre = np.einsum("nk,nkj->nj", tex.bary[a:b], world[tri])
                # Sub-texel sample points, mirrored into the triangle.
                offs = _subsample_offsets(k, rng)
                cx = np.stack([tex.x[a:b] + 0.5, tex.y[a:b] + 0.5], axis=1)
                sub = (cx[:, None, :] + offs[None]).reshape(-1, 2)
                tri_k = np.repeat(tri, k)
                bary = _into_triangle(_barycentric(px[tri_k], sub))
                pts = np.einsum("nk,nkj->nj", bary, world[tri_k]).reshape(b - a, k, 3)
                # Off the face's border by a few ray offsets: a point on a room's edge would
                # probe and shadow-test from inside the neighbouring wall.
                pts = move_toward(pts, face_centre[face][:, None, :], 4 * offset)
                centre = move_toward(centre, face_centre[face], 4 * offset)
                # Samples under a face pressed against this one (a housing on the ceiling) see
                # the inside of the housing: they leave the texel's mean; a texel with none
                # left is hidden.
                seen = ~result.hidden_at(np.repeat(face, k), pts.reshape(-1, 3)).reshape(b - a, k)
                hidden[a:b] = ~seen.any(axis=1)
                w_k = np.where(hidden[a:b, None], 1.0, seen.astype(np.float64))
                w_k /= w_k.sum(axis=1, keepdims=True)
                # Samples behind a wall / inside an object: move the texel's points out together.
                tangent = e1[tri] / np.maximum(np.linalg.norm(e1[tri], axis=1, keepdims=True), 1e-300)
                moved_c, moved = _move_out(caster, tri_n, centre, nrm, tangent,
                                           _PROBE_REACH * texel_size[tri], offset)
                pts = pts + (moved_c - centre)[:, None, :]
                centre = moved_c
                n_moved = int(moved.sum())
                P = pts.reshape(-1, 3)
                N = np.repeat(nrm, k, axis=0)
                rot = rng.random((len(P), 2))
                E_k = _point_irradiance(result, P, N, caster, offset, per_sample, rng,
                                        rot).reshape(b - a, k, 3)
                E = np.einsum("nk,nkc->nc", w_k, E_k)
                if textured:
                    # With the albedo the indirect light was reflected with, interpolated the
                    # same way: the texel's own texture value replaces it below.
                    both = _indirect_at(result, face, centre, nrm, L_ind_rho,
                                        E.max(axis=1) > 0, caster, offset)
                    ind, rho_i = both[:, :3], both[:, 3:]
                else:
                    ind = _indirect_at(result, face, centre, nrm, L_ind, E.max(axis=1) > 0,
                                       caster, offset)
                if irradiance:
                    # Lighting only: the direct light arriving, plus the indirect light this side
                    # reflects and transmits, divided by how much it reflects and transmits.
                    albedo = rho[face] + tau[face]
                    radiance[a:b] = E / np.pi + np.where(
                        albedo > 0, ind / np.where(albedo > 0, albedo, 1.0), 0.0)
                else:
                    if textured:
                        # A textured surface shows its texture over the texel's sample points,
                        # sharp: its own albedo takes the place of the elements' one.
                        rho_k = albedo_at(scene, np.repeat(face, k), bary,
                                          np.asarray(tgt.corner, np.int64)[tri_k]).reshape(
                                              b - a, k, 3)
                        rho_t = np.einsum("nk,nkc->nc", w_k, rho_k)
                        L = emission[face] + np.einsum("nk,nkc->nc", w_k, rho_k * E_k) / np.pi + ind * np.where(
                            rho_i > 0, rho_t / np.where(rho_i > 0, rho_i, 1.0), 1.0)
                    else:
                        L = emission[face] + rho[face] * E / np.pi + ind
                    trans = np.flatnonzero(tau[face].max(axis=1) > 0)
                    if len(trans):   # translucent faces pass on the other side's direct light
                        Pt = pts[trans].reshape(-1, 3)
                        Nt = -np.repeat(nrm[trans], k, axis=0)
                        Et = _point_irradiance(result, Pt, Nt, caster, offset, per_sample, rng,
                                               rng.random((len(Pt), 2)))
                        L[trans] += (tau[face[trans]] * np.einsum(
                            "nk,nkc->nc", w_k[trans], Et.reshape(len(trans), k, 3)) / np.pi)
                    radiance[a:b] = L
                return n_moved

            for a in range(0, n_tex, _TEXEL_CHUNK):
                b = min(a + _TEXEL_CHUNK, n_tex)
                moved_total += yield from in_background(
                    light, a, b, fraction=0.1 + 0.9 * done / max(total, 1),
                    message=f"lightmap {len(out) + 1}/{len(targets)}: {done}/{total} texels")
                done += b - a
                yield Step(0.1 + 0.9 * done / max(total, 1),
                           f"lightmap {len(out) + 1}/{len(targets)}: {done}/{total} texels")
            image = np.zeros((tgt.height, tgt.width, 3))
            image[tex.y, tex.x] = radiance
            mask = tex.mask(tgt.width, tgt.height)
            # Texels nobody sees (under a housing pressed against the ceiling) take their
            # visible neighbours' light as padding does: they hold the housing's inside, which
            # bilinear filtering would bleed past its outline.
            shown = mask.copy()
            shown[tex.y[hidden], tex.x[hidden]] = False
            image = dilate(image, shown, max(int(settings.lightmap_padding), 2) + 2, fill_rest=True)
            image = stitch_seams(image, shown, *seam_edges(geo, tgt, result.shown_side(tface)))
            if not np.isfinite(image).all():   # never write NaN: a bug, not bad input
                raise FloatingPointError("Non-finite lightmap texel computed; nothing was written")
            out.append(Lightmap(image.astype(np.float32), mask, moved_total,
                                int(tex.overlapping), time.perf_counter() - t0))
    finally:
        caster.close()
    return out
