"""Lightmap atlases: xatlas UVs, texel rasterisation and dilation (no Blender here).

The pieces a lightmap bake is built from:

* :func:`unwrap` — a lightmap UV atlas for triangle meshes with xatlas, at a texel density in
  texels per metre with padding between charts (several meshes may share one atlas);
* :func:`rasterize` — every texel centre a triangle covers, with its barycentric coordinates, so
  a texel's world position and normal are interpolated from its triangle;
* :func:`dilate` — spreading covered texels into the padding around them, so bilinear
  filtering and mip-maps near a chart's border do not fetch the (black) background.

Pixel coordinates: ``uv × (width, height)``; texel ``(x, y)`` covers ``[x, x+1) × [y, y+1)`` and
its centre is ``(x + ½, y + ½)``, as Blender samples images.
"""
from dataclasses import dataclass
from typing import List, Sequence

import numpy as np

from .errors import InvalidSettingsError

#: Charts are cut when their boundary is longer than this many texels. Why: xatlas' chart growth
#: is super-linear in chart size (blender-notes: a smooth 50k-triangle surface took 55 s as one
#: chart, 2.9 s with the boundary bounded).
_MAX_BOUNDARY_TEXELS = 2048.0
#: Texel centres closer than this (in pixels, barycentric scale) outside a triangle still count as
#: covered by it. Why: a centre exactly on a shared edge must belong to one of the two triangles,
#: and float32 UVs put it a hair outside both.
_EDGE_EPSILON = 1e-7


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
        atlas.add_mesh(np.ascontiguousarray(vertices, np.float32),
                       np.ascontiguousarray(triangles, np.uint32))
    chart = xatlas.ChartOptions()
    chart.max_boundary_length = _MAX_BOUNDARY_TEXELS / texels_per_metre
    pack = xatlas.PackOptions()
    pack.texels_per_unit = float(texels_per_metre)
    pack.padding = int(padding)
    pack.bilinear = True
    atlas.generate(chart, pack)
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
    """

    x: np.ndarray
    y: np.ndarray
    triangle: np.ndarray
    bary: np.ndarray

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
    pick = pick[first]
    return Texels(x[pick], y[pick], t[pick], np.clip(bary[pick], 0.0, 1.0)
                  / np.clip(bary[pick], 0.0, 1.0).sum(axis=1, keepdims=True))


def dilate(image: np.ndarray, mask: np.ndarray, texels: int) -> np.ndarray:
    """Spread covered texels (``mask``) ``texels`` rings outwards: each uncovered texel next to
    covered ones takes their mean (8-neighbourhood). Covered texels are unchanged.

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
    return out
