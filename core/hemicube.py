"""The hemicube (Cohen & Greenberg 1985): form factors by ray casting through hemicube cells.

A unit hemicube sits on the receiving point: the top face z = 1, x, y ∈ [−1, 1] and four half
side faces (x = ±1 or y = ±1, z ∈ [0, 1]) in the local frame whose z is the surface normal. Each
cell carries a *delta form factor*, the form factor from the point to the cell; the form factor to
a polygon is the sum over the cells through whose centres the polygon is the first thing seen.
Here each cell centre is one ray of a :class:`~.raycast.RayCaster` instead of a z-buffer pixel.
"""
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .errors import InvalidSettingsError

#: Rays per :meth:`RayCaster.intersect` call in :func:`hemicube_gather`; bounds the memory of
#: the direction, hit and key arrays (a few tens of bytes per ray).
MAX_BATCH_RAYS = 1 << 20


@dataclass(frozen=True)
class HemicubeCells:
    """The cells of one hemicube resolution, in the local frame (z = surface normal).

    Attributes
    ----------
    resolution : int
        Cells along an edge of the top face (even); a side face is resolution × resolution/2.
    directions : (c, 3) float64
        Unit directions through the cell centres, c = 3·resolution²: the top face first, then
        the half side faces x = +1, x = −1, y = +1, y = −1.
    delta : (c,) float64
        Delta form factors, normalised to sum to exactly 1 (every direction leaving the point
        lands in one cell).
    raw_sum : float
        Their sum before normalising (the midpoint rule's estimate of 1).
    """

    resolution: int
    directions: np.ndarray
    delta: np.ndarray
    raw_sum: float


def hemicube_cells(resolution):
    """The cells of a hemicube with ``resolution`` cells along the top face's edge (cached).

    Parameters
    ----------
    resolution : int
        Even, ≥ 2.

    Returns
    -------
    HemicubeCells
        Shared between callers: its arrays are read-only.
    """
    if isinstance(resolution, bool) or int(resolution) != resolution or resolution < 2 or resolution % 2:
        raise InvalidSettingsError(f"Hemicube resolution must be an even integer ≥ 2, got {resolution!r}")
    return _cells(int(resolution))


@lru_cache(maxsize=16)
def _cells(res):
    step = 2.0 / res
    da = step * step                                     # every cell is step × step
    full = -1.0 + (np.arange(res) + 0.5) * step          # centres along a full edge, [−1, 1]
    half = (np.arange(res // 2) + 0.5) * step            # centres up a side face, [0, 1]

    x, y = np.meshgrid(full, full, indexing="ij")
    x, y = x.ravel(), y.ravel()
    top_dir = np.stack([x, y, np.ones_like(x)], axis=1)
    # Top face: ΔF = ΔA / (π (x² + y² + 1)²).
    top_delta = da / (np.pi * (x * x + y * y + 1.0) ** 2)

    s, z = np.meshgrid(full, half, indexing="ij")         # s: the coordinate along the face
    s, z = s.ravel(), z.ravel()
    one = np.ones_like(s)
    # Side face at unit distance: ΔF = z ΔA / (π (s² + z² + 1)²), the same on all four faces.
    side_delta = z * da / (np.pi * (s * s + z * z + 1.0) ** 2)
    sides = [np.stack([one, s, z], 1), np.stack([-one, s, z], 1),
             np.stack([s, one, z], 1), np.stack([s, -one, z], 1)]

    directions = np.concatenate([top_dir] + sides)
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    delta = np.concatenate([top_delta] + [side_delta] * 4)
    raw_sum = float(delta.sum())
    delta = delta / raw_sum
    directions.setflags(write=False)
    delta.setflags(write=False)
    return HemicubeCells(res, directions, delta, raw_sum)


def local_frames(normals):
    """Right-handed orthonormal frames whose third axis is each normal.

    Parameters
    ----------
    normals : (k, 3) float64
        Surface normals (normalised here; must be non-zero).

    Returns
    -------
    (k, 3, 3) float64
        Rows: tangent, bitangent, normal, so ``local @ frame`` maps a local direction to world.
    """
    n = np.asarray(normals, dtype=np.float64)
    n = n / np.linalg.norm(n, axis=1)[:, None]
    # Cross with the world axis least aligned with n: |n × a| ≥ √(2/3), never near zero.
    axis = np.zeros_like(n)
    axis[np.arange(len(n)), np.argmin(np.abs(n), axis=1)] = 1.0
    t = np.cross(axis, n)
    t /= np.linalg.norm(t, axis=1)[:, None]
    b = np.cross(n, t)
    return np.stack([t, b, n], axis=1)


def hemicube_gather(origins, normals, caster, resolution, offset):
    """Hemicube form factors from points to whatever each cell's ray hits first.

    Parameters
    ----------
    origins : (k, 3) float64
        Receiving points.
    normals : (k, 3) float64
        Their unit normals (the hemicube's z axis).
    caster : RayCaster
        The scene; a hit is reported as the caster's triangle index.
    resolution : int
        Hemicube resolution (see :func:`hemicube_cells`).
    offset : float
        Rays start this far along the normal (scene units). Why: Embree's tnear is 0, so a ray
        from the surface itself could hit the receiver's own triangle.

    Returns
    -------
    origin : (n,) int64
        Index into ``origins``.
    prim : (n,) int64
        Triangle index of the caster; each (origin, prim) appears once, sorted.
    F : (n,) float64
        Form factor from origin to prim: the sum of the delta form factors of the cells that see
        prim first. Misses (cells that see nothing) are dropped, so a row sums to ≤ 1.
    """
    cells = hemicube_cells(resolution)
    origins = np.asarray(origins, dtype=np.float64)
    frames = local_frames(normals)
    c = len(cells.delta)
    per_batch = max(1, MAX_BATCH_RAYS // c)
    out_o, out_p, out_f = [], [], []
    for a in range(0, len(origins), per_batch):
        b = min(a + per_batch, len(origins))
        world = np.einsum("cj,kjl->kcl", cells.directions, frames[a:b])             # (n, c, 3)
        start = origins[a:b] + offset * frames[a:b, 2]
        prim, _ = caster.intersect(np.repeat(start, c, axis=0), world.reshape(-1, 3))
        hit = np.flatnonzero(prim >= 0)
        if len(hit) == 0:
            continue
        # One key per (origin, prim): sum the cells' delta form factors per key.
        stride = int(prim.max()) + 1
        uniq, inv = np.unique((hit // c) * stride + prim[hit], return_inverse=True)
        out_f.append(np.bincount(inv, weights=cells.delta[hit % c], minlength=len(uniq)))
        out_o.append(uniq // stride + a)
        out_p.append(uniq % stride)
    if not out_f:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    return (np.concatenate(out_o).astype(np.int64), np.concatenate(out_p).astype(np.int64),
            np.concatenate(out_f))
