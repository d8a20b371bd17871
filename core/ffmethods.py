"""Area-to-area form factors by the three methods compared in the 1991 PROSIM paper.

- ``HYBRID`` (Baum, Rushmeier, Winget 1989): Gauss–Legendre points on the receiver, the analytic
  point-to-polygon form factor (:func:`~.formfactor.point_polygon_form_factor`) to each source,
  and shadow rays only for the visibility fraction.
- ``HEMICUBE`` (Cohen & Greenberg 1985): hemicubes on the receiver, one ray per cell
  (:mod:`.hemicube`).
- ``MONTE_CARLO``: stratified points on both patches and the point-to-point kernel.

These are for tests, benchmarks and cross-checks of the bake's own form factors. Polygons are
(·, 4, 3) arrays: quads, or triangles whose 4th vertex repeats the first. A polygon's front is
the side its Newell normal points to (counter-clockwise winding seen from the front), and only
fronts exchange light: a receiver point behind a source's plane gets nothing from it.
"""
import numpy as np

from .errors import InvalidSettingsError
from .formfactor import point_polygon_form_factor, polygon_normals, sample_polygons
from .hemicube import hemicube_gather
from .tolerances import TOLERANCES

#: The methods :func:`area_form_factors` knows.
METHODS = ("HYBRID", "HEMICUBE", "MONTE_CARLO")

_PROBES = 4  # first-pass shadow rays per HYBRID pair; a pair whose probes all pass is clear
_EVAL_BUDGET = 1 << 18  # point-polygon or point-point evaluations per numpy batch (memory bound)
_RAY_BUDGET = 1 << 20  # shadow rays per RayCaster.visible call (memory bound)


def source_triangles(polygons, is_quad):
    """Triangles for a :class:`~.raycast.RayCaster` over polygons, and which polygon each is.

    Parameters
    ----------
    polygons : (m, 4, 3) float64
    is_quad : (m,) bool

    Returns
    -------
    triangles : (t, 3, 3) float64
        (0, 1, 2) of every polygon, then (0, 2, 3) of every quad.
    prim_source : (t,) int64
        Polygon index of each triangle.
    """
    quads = np.flatnonzero(is_quad)
    triangles = np.concatenate([polygons[:, [0, 1, 2]], polygons[quads][:, [0, 2, 3]]])
    return triangles, np.concatenate([np.arange(len(polygons)), quads]).astype(np.int64)


def receiver_quadrature(polygons, is_quad, order):
    """Quadrature points on polygons: Gauss–Legendre order × order in parameter space.

    Quads use the bilinear map, triangles the collapsed (Duffy) map
    x(u, v) = v0 + u((1 − v)(v1 − v0) + v(v2 − v0)), whose Jacobian u·2A cancels the collapse.
    ``order == 1`` is the one-point rule at the centroid.

    Parameters
    ----------
    polygons : (k, 4, 3) float64
    is_quad : (k,) bool
    order : int ≥ 1

    Returns
    -------
    points : (k, P, 3) float64, P = order²
    weights : (k, P) float64
        Area weights (m²); a row sums to the polygon's area (exactly for planar polygons).
    """
    v0, v1, v2, v3 = (polygons[:, None, i, :] for i in range(4))
    if order == 1:
        centre = np.where(is_quad[:, None], polygons.mean(axis=1), polygons[:, :3].mean(axis=1))
        return centre[:, None, :], polygon_normals(polygons)[1][:, None]
    x, w = np.polynomial.legendre.leggauss(order)
    x, w = 0.5 * (x + 1.0), 0.5 * w                      # [−1, 1] → [0, 1]
    u, v = (g.ravel()[None, :, None] for g in np.meshgrid(x, x, indexing="ij"))
    w2 = np.outer(w, w).ravel()[None, :]
    # Bilinear quad: ∂x/∂u = e1 + v q, ∂x/∂v = e3 + u q with q = v0 − v1 + v2 − v3.
    e1, e3, q = v1 - v0, v3 - v0, v0 - v1 + v2 - v3
    quad_pts = v0 + u * e1 + v * e3 + (u * v) * q
    quad_jac = np.linalg.norm(np.cross(e1 + v * q, e3 + u * q), axis=-1)
    # Duffy triangle: |∂x/∂u × ∂x/∂v| = u |(v1 − v0) × (v2 − v1)|.
    tri_pts = v0 + u * ((1.0 - v) * (v1 - v0) + v * (v2 - v0))
    tri_jac = u[..., 0] * np.linalg.norm(np.cross(v1 - v0, v2 - v1), axis=-1)
    points = np.where(is_quad[:, None, None], quad_pts, tri_pts)
    weights = w2 * np.where(is_quad[:, None], quad_jac, tri_jac)
    return points, weights


def area_form_factors(method, receivers, receiver_is_quad, sources, source_is_quad, caster=None, *,
                      order=8, resolution=64, samples=64, visibility_samples=16, rng=None,
                      prim_source=None):
    """Form factors F_receiver→source between every receiver and every source.

    Parameters
    ----------
    method : {"HYBRID", "HEMICUBE", "MONTE_CARLO"}
    receivers : (k, 4, 3) float64
        Planar quads, or triangles whose 4th vertex repeats the first (scene units).
    receiver_is_quad : (k,) bool
    sources : (m, 4, 3) float64
    source_is_quad : (m,) bool
    caster : RayCaster or None
        Occluding geometry. HYBRID and MONTE_CARLO: None means unoccluded. HEMICUBE: the scene
        its rays see, with ``prim_source``; None builds a private caster over the sources.
    order : int
        HYBRID: Gauss–Legendre order × order points per receiver. HEMICUBE: hemicubes at an
        order × order grid of receiver points (order 1: one at the centroid).
    resolution : int
        HEMICUBE: cells along the top face's edge (even).
    samples : int
        MONTE_CARLO: stratified points per patch; each pair evaluates samples² point pairs.
    visibility_samples : int
        HYBRID with a caster: stratified shadow rays per receiver point and source, for pairs
        whose first-pass probes are not all clear; a point's analytic value is scaled by the
        kernel-weighted fraction of its rays that pass.
    rng : numpy.random.Generator or None
        Jitter of the stratified samples; default ``np.random.default_rng(0)`` (deterministic).
    prim_source : (t,) int or None
        HEMICUBE with a caster: the source index of each caster triangle, −1 for occluders.

    Returns
    -------
    (k, m) float64
        F[i, j], dimensionless: the fraction of the energy leaving receiver i (Lambertian) that
        arrives at the front of source j.
    """
    if method not in METHODS:
        raise InvalidSettingsError(f"Unknown form-factor method {method!r}; choose one of {METHODS}")
    for name, value in (("order", order), ("samples", samples), ("visibility_samples", visibility_samples)):
        if int(value) != value or value < 1:
            raise InvalidSettingsError(f"{name} must be a positive integer, got {value!r}")
    receivers = np.asarray(receivers, dtype=np.float64)
    sources = np.asarray(sources, dtype=np.float64)
    receiver_is_quad = np.asarray(receiver_is_quad, dtype=bool)
    source_is_quad = np.asarray(source_is_quad, dtype=bool)
    rng = np.random.default_rng(0) if rng is None else rng
    pts = np.concatenate([receivers.reshape(-1, 3), sources.reshape(-1, 3)])
    scale = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    geo = _Geometry(receivers, receiver_is_quad, sources, source_is_quad, scale)
    if method == "HYBRID":
        return _hybrid(geo, caster, int(order), int(visibility_samples), rng)
    if method == "HEMICUBE":
        return _hemicube(geo, caster, prim_source, int(order), resolution)
    return _monte_carlo(geo, caster, int(samples), rng)


class _Geometry:
    """Receivers and sources with their normals, areas and the distances the methods use."""

    def __init__(self, receivers, r_quad, sources, s_quad, scale):
        self.recv, self.r_quad, self.src, self.s_quad = receivers, r_quad, sources, s_quad
        self.r_normal, self.r_area = polygon_normals(receivers)
        self.s_normal, self.s_area = polygon_normals(sources)
        # Why: a point this close to a plane counts as in it (coplanar patches exchange nothing).
        self.eps = TOLERANCES.plane_epsilon * scale
        # Why: Embree's tnear is 0 and coordinates are float32: start rays off the surfaces.
        self.offset = TOLERANCES.ray_offset * scale

    def pairs(self):
        """(receiver, source) index arrays of the pairs that can exchange: each has a vertex in
        front of the other's plane."""
        r_c, s_c = self.recv[:, 0], self.src[:, 0]
        src_front = (np.einsum("rj,smj->rsm", self.r_normal, self.src)
                     - np.einsum("rj,rj->r", self.r_normal, r_c)[:, None, None]).max(axis=2)
        recv_front = (np.einsum("sj,rmj->rsm", self.s_normal, self.recv)
                      - np.einsum("sj,sj->s", self.s_normal, s_c)[None, :, None]).max(axis=2)
        return np.nonzero((src_front > self.eps) & (recv_front > self.eps))


def _stratified(n, count, rng):
    """(n, count, 2) jittered stratified points in [0, 1)², an independent jitter per row (the
    s × t grid of :func:`~.formfactor.stratified_unit_square`)."""
    s = int(np.floor(np.sqrt(count)))
    while count % s:
        s -= 1
    t = count // s
    i, j = np.meshgrid(np.arange(s), np.arange(t), indexing="ij")
    cell = np.stack([i.ravel(), j.ravel()], axis=1).astype(np.float64)
    return (cell[None] + rng.random((n, count, 2))) / np.array([s, t], dtype=np.float64)


def _sample_jacobian(polygons, is_quad, uv):
    """(k, s) area density |∂x/∂(u, v)| of :func:`~.formfactor.sample_polygons` at uv (k, s, 2):
    the bilinear Jacobian for quads, the (constant) area for triangles, whose map is uniform."""
    v0, v1, v2, v3 = (polygons[:, None, i, :] for i in range(4))
    u, v = uv[..., 0:1], uv[..., 1:2]
    e1, e3, q = v1 - v0, v3 - v0, v0 - v1 + v2 - v3
    jac = np.linalg.norm(np.cross(e1 + v * q, e3 + u * q), axis=-1)
    area = polygon_normals(polygons)[1]
    return np.where(is_quad[:, None], jac, area[:, None])


def _hybrid(geo, caster, order, visibility_samples, rng):
    pts, w = receiver_quadrature(geo.recv, geo.r_quad, order)
    k, n_pts = w.shape
    ri, sj = geo.pairs()
    fp = np.zeros((len(ri), n_pts))
    per = max(1, _EVAL_BUDGET // n_pts)
    for a in range(0, len(ri), per):
        r, s = ri[a:a + per], sj[a:a + per]
        p = pts[r].reshape(-1, 3)
        f = point_polygon_form_factor(p, np.repeat(geo.r_normal[r], n_pts, axis=0),
                                      np.repeat(geo.src[s], n_pts, axis=0))
        # One-sided sources: a point behind (or in) the source's plane sees only its back.
        height = np.einsum("ij,ij->i", p - np.repeat(geo.src[s, 0], n_pts, axis=0),
                           np.repeat(geo.s_normal[s], n_pts, axis=0))
        fp[a:a + per] = np.where(height > geo.eps, f, 0.0).reshape(len(r), n_pts)
    if caster is not None and len(ri):
        fp *= _hybrid_visibility(geo, caster, pts, ri, sj, fp, visibility_samples, rng)
    F = np.zeros((k, len(geo.src)))
    F[ri, sj] = (fp * w[ri]).sum(axis=1) / w[ri].sum(axis=1)
    return F


def _hybrid_visibility(geo, caster, pts, ri, sj, fp, visibility_samples, rng):
    """(pairs, P) visible fraction of each source from each receiver point.

    First pass: ``_PROBES`` rays per pair between stratified points of the two patches (the
    source points in a random order, so the probes cross the gap in different directions). A
    pair whose informative probes all pass is taken as clear and casts nothing more; every other
    pair — blocked or partly blocked — casts ``visibility_samples`` stratified rays from each
    receiver point, and the point's fraction is the kernel-weighted share of its rays that pass.
    Why not also take "all probes blocked" as hidden: four rays crossing the middle of the gap
    can all hit a small central blocker while most of the pair is visible.
    """
    vis = np.ones_like(fp)
    active = np.flatnonzero((fp > 0).any(axis=1))
    if len(active) == 0:
        return vis
    n_probe = min(_PROBES, visibility_samples)
    r, s = ri[active], sj[active]
    org = sample_polygons(geo.recv[r], geo.r_quad[r], _stratified(len(active), n_probe, rng))
    uv_s = _stratified(len(active), n_probe, rng)
    uv_s = np.take_along_axis(uv_s, np.argsort(rng.random((len(active), n_probe)), axis=1)[..., None], 1)
    tgt = sample_polygons(geo.src[s], geo.s_quad[s], uv_s)
    # A target behind the receiver's plane says nothing (the ray would cross the receiver).
    front = np.einsum("pkj,pj->pk", tgt - org, geo.r_normal[r]) > geo.eps
    org = org + geo.offset * geo.r_normal[r][:, None]
    tgt = tgt + geo.offset * geo.s_normal[s][:, None]
    seen = caster.visible(org.reshape(-1, 3), tgt.reshape(-1, 3)).reshape(len(active), n_probe)
    clear = (seen | ~front).all(axis=1) & front.any(axis=1)
    todo = active[~clear]
    pair, col = np.nonzero(fp[todo] > 0)
    pair = todo[pair]
    per = max(1, _RAY_BUDGET // visibility_samples)
    for a in range(0, len(pair), per):
        pr, c = pair[a:a + per], col[a:a + per]
        r, s = ri[pr], sj[pr]
        p = pts[r, c]                                                            # (n, 3)
        uv = _stratified(len(pr), visibility_samples, rng)
        tgt = sample_polygons(geo.src[s], geo.s_quad[s], uv)                      # (n, V, 3)
        # Each ray counts with the point-to-point kernel cosθi·cosθj/r² of its sample (times the
        # map's area density), so the fraction is that of the form factor, not of the area: a
        # blocker over the middle of the gap hides the source's most heavily weighted part (an
        # unweighted fraction was 21 % low on the half-blocked squares of the tests). Samples
        # behind the point's tangent plane get weight 0.
        d = tgt - p[:, None]
        kernel = (np.maximum(np.einsum("nkj,nj->nk", d, geo.r_normal[r]), 0.0)
                  * np.maximum(-np.einsum("nkj,nj->nk", d, geo.s_normal[s]), 0.0)
                  / np.maximum(np.einsum("nkj,nkj->nk", d, d), 1e-300) ** 2)
        kernel *= _sample_jacobian(geo.src[s], geo.s_quad[s], uv)
        org = p + geo.offset * geo.r_normal[r]
        tgt = tgt + geo.offset * geo.s_normal[s][:, None]
        seen = caster.visible(np.repeat(org, visibility_samples, axis=0),
                              tgt.reshape(-1, 3)).reshape(len(pr), visibility_samples)
        total = kernel.sum(axis=1)
        vis[pr, c] = np.where(total > 0, (kernel * seen).sum(axis=1) / np.where(total > 0, total, 1.0), 1.0)
    return vis


def _hemicube(geo, caster, prim_source, order, resolution):
    own = caster is None
    if own:
        from .raycast import RayCaster
        triangles, prim_source = source_triangles(geo.src, geo.s_quad)
        caster = RayCaster(triangles)
    elif prim_source is None:
        raise ValueError("HEMICUBE with a caster needs prim_source (the source index of each triangle)")
    prim_source = np.asarray(prim_source, dtype=np.int64)
    try:
        pts, w = receiver_quadrature(geo.recv, geo.r_quad, order)
        k, n_pts = w.shape
        origin, prim, f = hemicube_gather(pts.reshape(-1, 3), np.repeat(geo.r_normal, n_pts, axis=0),
                                          caster, resolution, geo.offset)
    finally:
        if own:
            caster.close()
    src = prim_source[prim]
    keep = src >= 0
    F = np.zeros((k, len(geo.src)))
    np.add.at(F, (origin[keep] // n_pts, src[keep]), f[keep] * w.ravel()[origin[keep]])
    return F / w.sum(axis=1)[:, None]


def _monte_carlo(geo, caster, samples, rng):
    ri, sj = geo.pairs()
    F = np.zeros((len(geo.recv), len(geo.src)))
    per = max(1, _EVAL_BUDGET // (samples * samples))
    for a in range(0, len(ri), per):
        r, s = ri[a:a + per], sj[a:a + per]
        uv_r, uv_s = _stratified(len(r), samples, rng), _stratified(len(r), samples, rng)
        x = sample_polygons(geo.recv[r], geo.r_quad[r], uv_r)                  # (n, S, 3)
        y = sample_polygons(geo.src[s], geo.s_quad[s], uv_s)
        jx = _sample_jacobian(geo.recv[r], geo.r_quad[r], uv_r)              # (n, S)
        jy = _sample_jacobian(geo.src[s], geo.s_quad[s], uv_s)
        d = y[:, None, :, :] - x[:, :, None, :]                                 # (n, S, S, 3)
        r2 = np.einsum("nabj,nabj->nab", d, d)
        cos_r = np.maximum(np.einsum("nabj,nj->nab", d, geo.r_normal[r]), 0.0)
        cos_s = np.maximum(-np.einsum("nabj,nj->nab", d, geo.s_normal[s]), 0.0)
        # cosθi cosθj / (π r²) with both cosines still carrying a factor r: divide by r⁴.
        kernel = cos_r * cos_s / (np.pi * np.maximum(r2, 1e-300) ** 2)
        if caster is not None:
            nz = np.nonzero(kernel > 0)
            org = x[nz[0], nz[1]] + geo.offset * geo.r_normal[r][nz[0]]
            tgt = y[nz[0], nz[2]] + geo.offset * geo.s_normal[s][nz[0]]
            for b in range(0, len(org), _RAY_BUDGET):
                blocked = ~caster.visible(org[b:b + _RAY_BUDGET], tgt[b:b + _RAY_BUDGET])
                kernel[tuple(ix[b:b + _RAY_BUDGET][blocked] for ix in nz)] = 0.0
        # F_ij = (1/A_i) ∫∫ K dA_j dA_i, the uv samples weighted by both maps' Jacobians.
        integral = np.einsum("nab,na,nb->n", kernel, jx, jy) / (samples * samples)
        F[r, s] = integral / geo.r_area[r]
    return F


def strict_invariants(F, areas, closed=False, tol=TOLERANCES.invariant_slack, tiny=1e-12):
    """Assert non-negativity, reciprocity A_i F_ij = A_j F_ji and, if closed, unit row sums.

    Parameters
    ----------
    F : (n, n) float64
        Form factors F[i, j] = F_i→j.
    areas : (n,) float64
        Patch areas.
    closed : bool
        Whether the patches enclose space, so every row sums to 1.
    tol : float
        Relative slack for reciprocity, absolute for row sums and negativity.
    tiny : float
        Reciprocity skips pairs whose larger A·F is below ``tiny`` × the largest A·F.

    Returns
    -------
    dict
        ``reciprocity`` (worst relative difference) and ``row_sum`` (worst |Σ_j F_ij − 1|, or
        None when not closed).

    Raises
    ------
    AssertionError
        Naming the worst pair (or row) and its values.
    """
    F = np.asarray(F, dtype=np.float64)
    areas = np.asarray(areas, dtype=np.float64)
    i, j = np.unravel_index(np.argmin(F), F.shape)
    if F[i, j] < -tol:
        raise AssertionError(f"negative form factor F[{i},{j}] = {F[i, j]:.6g}")
    af = areas[:, None] * F
    big = np.maximum(af, af.T)
    judged = big > tiny * max(float(big.max()), 1e-300)
    rel = np.where(judged, np.abs(af - af.T) / np.where(judged, big, 1.0), 0.0)
    i, j = np.unravel_index(np.argmax(rel), rel.shape)
    if rel[i, j] > tol:
        raise AssertionError(
            f"reciprocity fails worst at pair ({i}, {j}): A_{i} F_{i},{j} = {af[i, j]:.9g} but "
            f"A_{j} F_{j},{i} = {af[j, i]:.9g} (relative difference {rel[i, j]:.3g} > {tol:g})")
    row_err = None
    if closed:
        rows = F.sum(axis=1)
        i = int(np.argmax(np.abs(rows - 1.0)))
        row_err = float(abs(rows[i] - 1.0))
        if row_err > tol:
            raise AssertionError(f"closed scene, but row {i} sums to {rows[i]:.9g} "
                                 f"(|Σ_j F_{i},j − 1| = {row_err:.3g} > {tol:g})")
    return {"reciprocity": float(rel.max()), "row_sum": row_err}
