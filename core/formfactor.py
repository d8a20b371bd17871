"""Analytic point-to-polygon form factors (Lambert's contour formula; Baum, Rushmeier, Winget 1989).

For a differential area at ``p`` with unit normal ``n`` and a polygon ``v_1..v_m`` with
``R_k = v_k − p``::

    F_dA→A = (1/2π) |Σ_k γ_k · n·(R_k × R_{k+1}) / |R_k × R_{k+1}||,   γ_k = ∠(R_k, R_{k+1})

valid for the part of the polygon in front of the tangent plane of ``p``: each polygon is clipped to
that plane first. The contour sum is a sum over edges, so clipping needs no polygon compaction:
every edge contributes its clipped part, and the one edge the clip adds (from where the contour
leaves the half-space to where it re-enters) lies in the tangent plane.
"""
import numpy as np

from .tolerances import TOLERANCES

_TWO_PI = 2.0 * np.pi


def _edge_terms(a, b, n, eps):
    """Σ contribution of the segments a→b (..., 3) seen from the origin with normal n."""
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    cx = ay * bz - az * by
    cy = az * bx - ax * bz
    cz = ax * by - ay * bx
    cn = np.sqrt(cx * cx + cy * cy + cz * cz)
    dot = ax * bx + ay * by + az * bz
    gamma = np.arctan2(cn, dot)
    scale = np.sqrt((ax * ax + ay * ay + az * az) * (bx * bx + by * by + bz * bz))
    ok = cn > eps * np.maximum(scale, 1e-300)
    cdotn = cx * n[..., 0] + cy * n[..., 1] + cz * n[..., 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        term = gamma * cdotn / np.where(ok, cn, 1.0)
    return np.where(ok, term, 0.0)


def point_polygon_form_factor(p, n, polygons, eps=TOLERANCES.contour_epsilon):
    """Unoccluded form factor from differential areas to polygons, clipped to each tangent plane.

    Parameters
    ----------
    p : (k, 3) float64
        Receiving points.
    n : (k, 3) float64
        Unit normals of the receiving points.
    polygons : (k, m, 3) float64
        Convex planar polygons (one per point), any winding; a triangle may be given as a quad
        whose last vertex repeats its first (the zero-length edge contributes nothing).
    eps : float
        Relative length below which a cross product counts as zero.

    Returns
    -------
    (k,) float64 form factors in [0, 1].
    """
    R = polygons - p[:, None, :]
    d = np.einsum("kmj,kj->km", R, n)
    a = R
    b = np.roll(R, -1, axis=1)
    da = d
    db = np.roll(d, -1, axis=1)
    ina = da >= 0.0
    inb = db >= 0.0
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(ina != inb, da / np.where(ina != inb, da - db, 1.0), 0.0)
    x = a + t[..., None] * (b - a)               # crossing point on each edge that crosses
    a_clip = np.where(ina[..., None], a, x)
    b_clip = np.where(inb[..., None], b, x)
    terms = _edge_terms(a_clip, b_clip, n[:, None, :], eps)
    terms = np.where(ina | inb, terms, 0.0)
    total = terms.sum(axis=1)

    # Closing edge: from the exit point (in → out) to the entry point (out → in).
    exits = ina & ~inb
    entries = ~ina & inb
    has_clip = exits.any(axis=1) & entries.any(axis=1)
    if has_clip.any():
        rows = np.flatnonzero(has_clip)
        xe = x[rows, exits[rows].argmax(axis=1)]
        xn = x[rows, entries[rows].argmax(axis=1)]
        total[rows] += _edge_terms(xe, xn, n[rows], eps)
    return np.clip(np.abs(total) / _TWO_PI, 0.0, 1.0)


def polygon_normals(polygons):
    """Newell normals and areas of (k, m, 3) polygons → ((k, 3) unit, (k,) area)."""
    nxt = np.roll(polygons, -1, axis=1)
    nv = 0.5 * np.cross(polygons, nxt).sum(axis=1)
    area = np.linalg.norm(nv, axis=1)
    return nv / np.maximum(area, 1e-300)[:, None], area


def move_toward(points, targets, distance):
    """``points`` (…, 3) moved ``distance`` towards ``targets`` (broadcastable), at most halfway.

    Shadow-ray ends are pulled back along the segment towards the ray's origin this way (not
    along the shooter's normal: that would push a point on a shared edge through the
    neighbouring face), and lightmap samples are moved off their face's border."""
    d = targets - points
    n = np.sqrt(np.einsum("...j,...j->...", d, d))[..., None]
    return points + d * np.minimum(distance / np.maximum(n, 1e-300), 0.5)


def stratified_unit_square(count, rng):
    """(count, 2) jittered stratified points in [0, 1)² (an s×t grid with s·t = count)."""
    s = int(np.floor(np.sqrt(count)))
    while count % s:
        s -= 1
    t = count // s
    i, j = np.meshgrid(np.arange(s), np.arange(t), indexing="ij")
    u = (i.ravel() + rng.random(count)) / s
    v = (j.ravel() + rng.random(count)) / t
    return np.stack([u, v], axis=1)


def sample_polygons(polygons, is_quad, uv):
    """Map unit-square samples onto quads (bilinear) and triangles (area-uniform).

    Parameters
    ----------
    polygons : (k, 4, 3) float64 — a triangle's 4th vertex repeats its first
    is_quad : (k,) bool
    uv : (k, s, 2) or (s, 2) float64 in [0, 1)

    Returns
    -------
    (k, s, 3) float64 points.
    """
    if uv.ndim == 2:
        uv = np.broadcast_to(uv, (polygons.shape[0],) + uv.shape)
    # Each sample's weights on the four corners, then one batched (s, 4) @ (4, 3) per polygon.
    return sample_weights(is_quad, uv) @ polygons


def sample_weights(is_quad, uv):
    """(k, s, 4) the corner weights of :func:`sample_polygons`' points (which are these weights
    times the corners): bilinear for quads; triangles remapped area-uniformly (u ← √u, v
    scaled by it), their 4th weight 0. ``uv`` (k, s, 2)."""
    u, v = uv[..., 0], uv[..., 1]
    tri = ~np.asarray(is_quad, bool)[:, None]
    su = np.where(tri, np.sqrt(u), u)
    a = 1 - su
    w = np.empty(u.shape + (4,))
    w[..., 0] = np.where(tri, a, a * (1 - v))
    w[..., 1] = su * (1 - v)
    w[..., 2] = su * v
    w[..., 3] = np.where(tri, 0.0, a * v)
    return w


def sub_templates(s):
    """Parameter-space corners of an s×s split: quads (s², 4, 2) in (u, v), triangles (s², 4, 2)
    in barycentric (a, b) with the 4th corner repeating the first."""
    quads = []
    for j in range(s):
        for i in range(s):
            quads.append([(i / s, j / s), ((i + 1) / s, j / s), ((i + 1) / s, (j + 1) / s),
                          (i / s, (j + 1) / s)])
    tris = []
    for i in range(s):
        for j in range(s - i):
            a = [(i / s, j / s), ((i + 1) / s, j / s), (i / s, (j + 1) / s)]
            tris.append(a + [a[0]])
            if i + j <= s - 2:
                b = [((i + 1) / s, j / s), ((i + 1) / s, (j + 1) / s), (i / s, (j + 1) / s)]
                tris.append(b + [b[0]])
    return np.array(quads), np.array(tris)
