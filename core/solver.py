"""The radiosity solvers and the form-factor rows they share.

Form factors (``settings.form_factor_method``): ``HYBRID`` as below; ``HEMICUBE`` — a hemicube of
rays at each shooter's centroid; ``MONTE_CARLO`` — stratified point-to-area sampling of the
shooter. All three produce the same rows, so the solvers do not know which ran.

A patch's row says what every receiver (element vertex) gathers from the patch's elements: the
analytic point-to-polygon form factor times a visibility fraction from shadow rays to stratified
points on the patch (Wallace, Elmquist, Haines 1989; Baum, Rushmeier, Winget 1989), spread over
the elements by their share (substructuring, Cohen et al. 1986: cost follows the patches, the
answer the elements). Everything is radiance (W m⁻² sr⁻¹): a receiver of reflectance ρ gains
``ρ · ΔL · F`` from a shooter of radiance ``ΔL``. The three RGB bands share every form factor and
every ray. Values are float64 throughout; only ray coordinates become float32, in raycast.py.

Solvers (``settings.solver``, see :func:`choose_solver`):

* ``PROGRESSIVE`` — progressive refinement shooting (Cohen, Chen, Wallace, Greenberg 1988) of the
  brightest patches, several per Embree batch, with overshooting (Feda & Purgathofer 1992) and
  Cohen's ambient term. Rows are cached within a memory budget, so a patch shot again costs no
  rays.
* ``GAUSS_SEIDEL`` / ``JACOBI`` — gathering with the full receiver × receiver matrix built from the
  same rows (the source paper's first solver), with the ambient estimate as a coarse correction.
* ``RAY_GATHER`` — for large scenes: emitting patches shoot once with the analytic rows, then
  Jacobi sweeps gather through a sparse table of cosine-weighted rays cast once from every
  receiver (one per point and normal), each hit weighted onto the corners around it. Cost and
  memory are linear in the receivers, where shooting is quadratic.

Everything the solvers build from geometry alone — rows, the matrix, the ray table, the escape
fractions — lives in one store (:func:`form_factor_rows`), which a relight (new colours, the same
geometry) hands back to :func:`solve_steps`.

Both stop when the unshot power (for gathering: the residual, which is the same thing) falls
below ``settings.unshot_threshold`` of the power that stays in the scene, or at the shot and time
limits, and report an error estimate and the energy balance.
"""
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import cached_property, lru_cache
import os
import time

import numpy as np

from .steps import Step, drive, in_background
from .hemicube import hemicube_cells, local_frames
from .formfactor import (move_toward, point_polygon_form_factor, sample_polygons, sample_weights,
                         stratified_unit_square, sub_templates)
from .hierarchy import bilinear_weights, bubble_weights, clamped_barycentrics
from .lights import direct_irradiance as lights_irradiance, light_irradiance
from .raycast import RayCaster
from .scene import AREA, POINT, SPOT
from .tolerances import TOLERANCES

#: Rec. 709 luminance weights: how unshot RGB power is ranked and measured.
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
_PAIR_CHUNK = 1 << 16
#: Most form-factor entries the patches of one shooting step may hold (~40 bytes each while
#: they are computed): fewer patches per step where rows are huge (fine elements, big patches).
_STEP_ENTRIES = 1 << 25
#: Most (pair, element) entries the far field expands at once (memory: ~100 bytes each).
_EXPAND_CHUNK = 1 << 21
#: Rows over this many candidate receivers or more first look at what each shooter can see (see
#: :meth:`_Rows._reach_maps`): the pairs it cannot get no form factor and no visibility rays.
#: Why: a lamp's rows on a floor of 20 rooms went to every receiver of every room, each pair
#: paying its analytic form factor and probe rays only to find it behind a wall (the bench's
#: floor plan: the 256 bright patches' rows 17.6 s, the lamps' 11.7 s, for 1.6 M entries; with
#: the maps 6.4 and 5.8 s, and 0.003 % of the rows' form factors left out) — work that grows
#: with the square of the floor. (The office, 18 000 receivers, is below it: its rows are the
#: same, ray for ray.)
_REACH_MIN = 1 << 15
#: The depth maps' cells across the disc of the shooter's hemisphere (Lambert's equal-area
#: projection: 0.044–0.0625 rad a cell); at 48, 0.06 % of the bright rows' form factors were left
#: out, at 64 0.000 % …
_REACH_RES = 64
#: … each cell holding the deepest hit of the (2k + 1)² cells around it, k = _REACH_DILATE …
_REACH_DILATE = 1
#: … and a receiver is seen where it is no farther than this share beyond that depth, plus
#: _REACH_SLACK × the scene's diagonal, from any of the five origins (centre and corners).
_REACH_MARGIN = 0.05
_REACH_SLACK = 1e-3
#: The voxels (this share of the scene's diagonal) the rays land in, with their neighbours, hold
#: the candidates the maps test (a shooter's receivers lie where its rays land): the facing test
#: and the maps' then cost the visible part of the floor, not all of it.
_REACH_VOXEL = 1.0 / 64
#: Cosine-weighted rays per patch that measure how much of its light leaves the scene.
_ESCAPE_RAYS = 32
#: A pair is near-field when the receiver is closer to the patch centroid than this many patch
#: sizes. Why: there the form factor is dominated by the part of the patch next to the receiver,
#: so an area-uniform visibility fraction is wrong (a block's base sees the floor outside it).
_NEAR = 1.5
#: Near-field elements are split into sub-polygons while a sub-polygon's form factor exceeds
#: _NEAR_SPLIT_F (at most _NEAR_DEPTH times); each leaf has one shadow ray and shoots the unshot
#: radiance interpolated from its element's corners, so light next to a discontinuity (a block's
#: base) is neither averaged away nor lost to a single unlucky ray.
_NEAR_SPLIT_F = 0.01
_NEAR_DEPTH = 6
#: An emitter's pair whose probe rays all agree is refined with the full light samples only when
#: its unoccluded share of the receiver's direct light from emitting patches is at least this.
#: Why: one bright lamp's missed penumbra is visible noise at full strength, but a floor of many
#: luminaires would refine every pair of every lamp with every receiver, through every wall
#: (the 20-room floor plan: 161 M rays instead of 61 M), for shares of a few per cent whose
#: independent errors average out.
_EMITTER_SHARE = 1.0 / 16.0
#: Such a pair's elements in a penumbra — their rays disagree, or agree while the element's
#: corners disagree with them — are measured again with this many times their rays (at most
#: _EMITTER_PENUMBRA_MAX), the new estimate replacing the old. Why: with 9 rays an element the
#: Cornell light's direct light was 2.3 % off Cycles' (relative RMSE), nearly all of it in the
#: penumbrae; so it is 0.9 % for 3.3× the direct light's rays (64 light samples everywhere: 1.2 %
#: for as many rays; 256: 0.8 % for 12×).
_EMITTER_PENUMBRA = 8
_EMITTER_PENUMBRA_MAX = 256
#: Rays in one batch of that re-measure (its arrays stay near 100 MB).
_PENUMBRA_RAYS = 1 << 19
#: The gather rays' scene of elements (:meth:`_Rows.leaf_scene`) is built up to this many
#: elements in faces of several (about 0.2 kB each in Embree's scene).
_LEAF_SCENE_MAX = 1 << 22
_UNIT_QUAD = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
_UNIT_TRI = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])


_LATTICES = {}


def _lattice(n):
    """(n, 2) a rank-1 lattice in [0, 1)²: points (i/n, i·g/n mod 1), g the generator with the
    largest minimum distance on the torus (a Fibonacci lattice where n is a Fibonacci number)."""
    if n not in _LATTICES:
        i = np.arange(1, n)
        best, best_g = -1.0, 1
        for g in range(1, n // 2 + 1):
            if np.gcd(g, n) != 1:
                continue
            x = i / n
            y = (i * g % n) / n
            dx, dy = np.minimum(x, 1 - x), np.minimum(y, 1 - y)
            d = float(np.min(dx * dx + dy * dy))
            if d > best:
                best, best_g = d, g
        k = np.arange(n)
        _LATTICES[n] = np.stack([(k + 0.5) / n, (k * best_g % n) / n], axis=1)
    return _LATTICES[n]


def _wrapped(x):
    """``x`` in [0, 2) wrapped into [0, 1), in place: the same values as ``x % 1.0`` (x − 1 is
    exact there), at a third of its cost."""
    x -= x >= 1
    return x


def _sum_by_key(key, val):
    """(unique keys, the sum of ``val`` for each): non-negative int64 ``key`` sorted with each
    entry's index in its low bits (one sort of plain integers, not np.unique's argsort: 40 %
    faster), so that equal keys' values are summed in their given order."""
    bits = max(int(len(key)).bit_length(), 1)
    if len(key) == 0 or int(key.max()).bit_length() + bits > 62:
        k, inv = np.unique(key, return_inverse=True)
        return k, np.bincount(inv.ravel(), val, minlength=len(k))
    packed = (key << bits) | np.arange(len(key))
    packed.sort()
    k = packed >> bits
    start = np.flatnonzero(np.concatenate([[True], k[1:] != k[:-1]]))
    return k[start], np.add.reduceat(val[packed & ((1 << bits) - 1)], start)


def _row_sums(flat, val, stride, rows, a, n):
    """CSR (row, start, col, val / n) of the sums of ``val`` (> 0) by key ``flat`` = row ·
    ``stride`` + column (rows in order, the first at position ``a``) over ``rows`` rows."""
    if stride <= 32 * len(flat) / max(rows, 1):
        # Few columns against the entries a row makes (a small scene): sum into dense
        # (rows × columns) blocks of 2²⁰ — no sort; the same sums, added in the same order.
        m = max(1, (1 << 20) // stride)
        cut = np.searchsorted(flat, np.arange(0, rows + m, m) * stride)
        keys, parts = [], []
        for lo, hi, r0 in zip(cut[:-1], cut[1:], range(0, rows, m)):
            f = flat[lo:hi] - r0 * stride
            dense = np.bincount(f, val[lo:hi], minlength=m * stride)
            # (every value kept is > 0: a bool scan, 5× faster than one of floats)
            k = np.flatnonzero(dense > 0)
            keys.append(k + r0 * stride)
            parts.append(dense[k])
        key, sums = np.concatenate(keys), np.concatenate(parts)
    else:
        key, sums = _sum_by_key(flat, val)
    row = key // stride + a
    start = np.flatnonzero(np.concatenate([[True], row[1:] != row[:-1]]))
    return (row[start].astype(np.int32), start, (key % stride).astype(np.int32),
            (sums / n).astype(np.float32))


def _cosine_directions(uv, normals):
    """(k, n, 3) cosine-weighted directions (Malley's method) about ``normals`` (k, 3) from unit-
    square samples ``uv`` (k, n, 2), in ``uv``'s float type."""
    rad = np.sqrt(uv[..., 0])
    phi = (2 * np.pi) * uv[..., 1]
    local = np.stack([rad * np.cos(phi), rad * np.sin(phi), np.sqrt(1 - uv[..., 0])], axis=-1)
    return local @ local_frames(normals).astype(uv.dtype, copy=False)   # (k, n, 3) @ (k, 3, 3)


def _map_param(parent, is_quad, local, shared=False):
    """Map local coordinates into parent polygons (bilinear for quads, affine for triangles).

    parent : (n, 4, d) corners; local : (n, m, 2) per parent, or with ``shared`` a template
    (m, ..., 2) for every parent. Returns (n, m, d) or (n, m, ..., d).
    """
    if shared:
        lo = local[None]
        extra = (slice(None),) + (None,) * (local.ndim - 1)
    else:
        lo = local
        extra = (slice(None), None)
    c = [parent[:, i][extra] for i in range(4)]
    u = lo[..., 0:1]
    v = lo[..., 1:2]
    quad = (1 - u) * (1 - v) * c[0] + u * (1 - v) * c[1] + u * v * c[2] + (1 - u) * v * c[3]
    tri = c[0] + u * (c[1] - c[0]) + v * (c[2] - c[0])
    mask = is_quad.reshape((-1,) + (1,) * (quad.ndim - 1))
    return np.where(mask, quad, tri)


def clear_plane_pairs(grid, diagonal, max_planes=64, max_work=2e8):
    """Which pairs of face planes have nothing between them (Baum et al. 1989: no visibility rays
    where a pair is known unoccluded — the walls of an empty convex room).

    Faces are grouped by their (unoriented) plane. Planes ``a`` and ``b`` are clear when no face on
    another plane reaches into the bounding box of the faces on ``a`` and ``b`` (shrunk by a hair,
    so the walls that merely bound it do not count): any segment between them lies in their
    convex hull, inside that box. Conservative; only the ``max_planes`` largest planes are
    considered.

    Returns
    -------
    face_plane : (F,) int64 — plane of each face (−1: not considered)
    clear : (n, n) bool or None (None: nothing considered)
    """
    c = grid.corners
    n = grid.normal
    F = len(c)
    if F == 0:
        return np.zeros(0, np.int64), None
    big = n[np.arange(F), np.argmax(np.abs(n), axis=1)]
    sign = np.where(big < 0, -1.0, 1.0)
    nn = n * sign[:, None]
    d = np.einsum("ij,ij->i", nn, c[:, 0])
    key = np.concatenate([np.round(nn * 1e6), np.round(d / (diagonal * 1e-6))[:, None]], axis=1)
    _, plane = np.unique(key, axis=0, return_inverse=True)
    plane = plane.ravel()
    n_planes = plane.max() + 1
    lo, hi = c.min(axis=1), c.max(axis=1)
    area = np.bincount(plane, np.linalg.norm(np.cross(c[:, 2] - c[:, 0], c[:, 1] - c[:, 0]), axis=1),
                       minlength=n_planes)
    keep = np.argsort(-area)[:max_planes]
    m = len(keep)
    if m * m * F > max_work:
        return np.full(F, -1), None
    remap = np.full(n_planes, -1)
    remap[keep] = np.arange(m)
    fp = remap[plane]
    plo = np.stack([lo[plane == k].min(axis=0) for k in keep])
    phi = np.stack([hi[plane == k].max(axis=0) for k in keep])
    eps = 1e-6 * diagonal
    # Face f reaches into the box of planes a and b (shrunk by eps) when, on every axis,
    # lo_f < max(hi_a, hi_b) − eps and hi_f > min(lo_a, lo_b) + eps — each an "a or b" of a
    # per-plane test — and it lies on neither plane: (m, F) bit sets, packed 8 faces a byte.
    def bits(x):
        return np.packbits(x, axis=1)                                    # (m, ⌈F/8⌉) uint8

    below = [bits(lo[None, :, k] < phi[:, None, k] - eps) for k in range(3)]
    above = [bits(hi[None, :, k] > plo[:, None, k] + eps) for k in range(3)]
    off = bits(plane[None, :] != keep[:, None])
    clear = np.zeros((m, m), bool)
    for a in range(m):
        inside = off[a] & off                                            # (m, ⌈F/8⌉)
        for k in range(3):
            inside &= (below[k][a] | below[k]) & (above[k][a] | above[k])
        clear[a] = ~inside.any(axis=1)
    np.fill_diagonal(clear, False)   # faces on one plane never see each other anyway
    return np.where(fp >= 0, fp, -1), clear


#: A leaf's four children in its own parameter space (quads: 2×2 cells; triangles: 4 triangles).
_CHILD_TEMPLATES = sub_templates(2)


@dataclass(frozen=True)
class Solution:
    """Radiance at every receiver and the solve's statistics.

    Attributes
    ----------
    receiver_radiance : (R, 3) float64 — exitant radiance, including emission and ambient
    unshot_fraction : float — unshot power left / power that stays in the scene (luminance):
        power first emitted minus what shots sent out of the scene (a wall's outer side, a window)
    escaped_fraction : float — power that left the scene / power first emitted
    ambient : (3,) float64 — the ambient radiance added for what was left unshot
    shots : int — patches shot
    steps : int — shooting steps (batches)
    rows_computed : int — form-factor rows computed (the rest came from the cache)
    seconds_form_factors : float — time spent computing rows (rays included)
    gathered : (R,) bool — receivers that light reached
    rays_skipped : int — shadow rays not cast because the pair was known unoccluded
    solver : str — which solver ran (``"PROGRESSIVE"``, ``"GAUSS_SEIDEL"``, ``"JACOBI"``);
        ``steps`` counts its shooting steps or sweeps
    error_estimate : float — the part of the answer the solve left to the ambient term,
        relative to the mean exitant radiance (luminance): a bound on the remaining error
    energy : EnergyBalance — emitted, absorbed, escaped, discretisation and unshot power
    escape_rays : int — rays cast to measure what leaves the scene (included in the caster's
        count; no shadow rays)
    """

    receiver_radiance: np.ndarray
    unshot_fraction: float
    escaped_fraction: float
    ambient: np.ndarray
    shots: int
    steps: int
    rows_computed: int
    seconds_form_factors: float
    gathered: np.ndarray = None
    rays_skipped: int = 0
    solver: str = "PROGRESSIVE"
    error_estimate: float = 0.0
    energy: "EnergyBalance" = None
    escape_rays: int = 0


class _Rows:
    """Form-factor rows of patches, computed in batches and cached within a byte budget."""

    def __init__(self, h, caster, settings, tol, rng):
        self.h = h
        self.caster = caster
        self.settings = settings
        self.tol = tol
        self.rng = rng
        self.cache = {}
        self.bytes = 0
        self.budget = settings.form_factor_cache_mb * 2 ** 20
        self.computed = 0
        self.seconds = 0.0
        threads = settings.threads or os.cpu_count() or 1
        self.pool = ThreadPoolExecutor(2) if threads > 1 else None
        self.offset = tol.ray_offset * h.diagonal
        self.eps = tol.plane_epsilon * h.diagonal
        # Receiver data used for every row.
        self.r_point = h.receiver_point
        self.r_normal = h.receiver_normal
        self.r_origin = h.receiver_point + h.receiver_normal * self.offset
        #: Where ray gathering's rays start (see Tolerances.gather_inset).
        self.g_origin = h.receiver_gather_point + h.receiver_normal * self.offset
        self.r_ndotp = np.einsum("ij,ij->i", h.receiver_normal, h.receiver_point)
        self.element_polygon = h.receiver_position[h.element_vertices]       # (E, 4, 3)
        #: (R,) bool: receivers at their surface point, not inset (inside a face, elements all
        #: around them).
        self.uninset = (h.receiver_point == h.receiver_position).all(axis=1)
        self.patch_order = np.argsort(h.element_patch, kind="stable")
        self.patch_start = np.searchsorted(h.element_patch[self.patch_order],
                                           np.arange(h.n_patches + 1))
        self.method = settings.form_factor_method
        self._mc = {}
        #: What the full-matrix and ray-gather solvers built (colour-free), for a relight.
        self.saved = {}
        self.counted = set()
        self.f_sum = np.zeros(h.n_receivers)
        self.rays_skipped = 0
        W = h.grid.width
        rf = h.receiver_key // (W * W)
        self.r_face = np.concatenate([rf, rf])
        self.face_plane, self.clear = clear_plane_pairs(h.grid, h.diagonal)
        self.w = _corner_weights(h)
        self.receiver_weight = np.bincount(h.element_vertices.ravel(),
                                           (h.element_area[:, None] * self.w).ravel(),
                                           minlength=h.n_receivers)
        self.prim_face = h.grid.triangles()[1]
        self.face_single = np.diff(h.face_elements) == 1
        ratio = (h.patch_size / h.patch_size_target) ** 2
        self.samples = np.clip(np.round(settings.visibility_samples * ratio), 1,
                               settings.visibility_samples).astype(np.int64)
        # Emitting patches carry the direct light and its sharp shadows: a small bright one is
        # not sampled less for being small, and it sets its shadows with the light samples.
        self.emitter = h.patch_emission.max(axis=1) > 0
        self.samples[self.emitter] = max(settings.visibility_samples, settings.light_samples)
        self.emitter_light = _emitter_light(h, self.emitter)

    @cached_property
    def leaf_scene(self):
        """The gather rays' Embree scene, whose triangles are the elements themselves where a
        face has several: a hit names its element and its weights at once (Embree's
        barycentrics), with no search of the face's quadtree for it. Faces of one element, and
        quads that are not flat (their elements' triangles would not lie in the face's), keep the
        face's own triangles.

        Returns
        -------
        None when every face is one element, else (caster, face, elem, second):
        caster : RayCaster — its rays are counted in ``self.caster``'s
        face : (t,) int64 — each triangle's input face
        elem : (t,) int64 — its side-0 element, −1 where it is the face's own
        second : (t,) bool — it is a (0, 2, 3) half (of the face's quad, or of its element's)
        """
        h, grid = self.h, self.h.grid
        counts = np.diff(h.face_elements)
        c, n = grid.corners, grid.normal
        size = np.linalg.norm(c[:, 2] - c[:, 0], axis=1)
        lift = np.abs(np.einsum("ij,ij->i", c[:, 3] - c[:, 0], n))
        split = (counts > 1) & (~grid.is_quad | (lift <= 1e-7 * size))
        if not split.any():
            return None
        F = len(c)
        tris, t_face = grid.triangles()
        t_second = np.arange(len(t_face)) >= F
        whole = ~split[t_face]
        leaf = np.flatnonzero(split[np.repeat(np.arange(F), counts)])
        if len(leaf) > _LEAF_SCENE_MAX:
            return None                 # (its memory: the quadtree search finds them instead)
        poly = self.element_polygon[leaf]
        quad = np.flatnonzero(h.element_nverts[leaf] == 4)
        tris = np.concatenate([tris[whole], poly[:, [0, 1, 2]], poly[quad][:, [0, 2, 3]]])
        elem = np.concatenate([np.full(int(whole.sum()), -1), leaf, leaf[quad]])
        face = np.concatenate([t_face[whole], h.element_face[leaf], h.element_face[leaf[quad]]])
        second = np.concatenate([t_second[whole], np.zeros(len(leaf), bool),
                                 np.ones(len(quad), bool)])
        return RayCaster(tris, threads=1), face, elem, second

    @cached_property
    def _prim_table(self):
        """Per triangle of the gather rays' scene (:attr:`leaf_scene`, or the faces' own): what
        :meth:`_hit_corners` reads of a hit, one gather each.

        face : (T,) int64 — its input face
        second : (T,) bool — a (0, 2, 3) half
        cols : (2T, 4) int64 — row 2t + s: the receivers at the corners of its element (its
            face's, for a face of one element or one the quadtree must search) on side s
        element : (T,) int64 — its side-0 element (−1: the quadtree finds it)
        bilinear : (T,) bool — an element quad's own triangle: bilinear weights
        look : (T,) bool — a triangle of a face of several elements, not an element's own
        """
        h = self.h
        F = len(h.grid.corners)
        R0 = h.n_receivers // 2
        scene = self.leaf_scene
        if scene is None:
            face = self.prim_face
            elem, second = np.full(len(face), -1), np.arange(len(face)) >= F
        else:
            _, face, elem, second = scene
        cols = self._side_corners.reshape(F, 2, 4)[face]                    # (T, 2, 4)
        on = np.flatnonzero(elem >= 0)
        # Side 1's receivers in side 0's corner order (its elements list them reversed), as the
        # hit's weights come.
        for s in (0, 1):
            cols[on, s] = h.element_vertices[elem[on]] + s * R0
        single = self.face_single[face]
        element = np.where(single, h.face_elements[face], elem)
        bilinear = (elem >= 0) & (h.element_nverts[np.maximum(elem, 0)] == 4)
        return (face, second, cols.reshape(-1, 4), element, bilinear, ~single & (elem < 0))

    @cached_property
    def _normal32(self):
        """(F, 3) float32 face normals: a hit's side is the sign of its float32 ray's dot."""
        return self.h.grid.normal.astype(np.float32)

    @cached_property
    def _side_corners(self):
        """(2F, 4) the receivers at face f's corners on side s in row 2f + s (−1 pad): a hit's
        four in one contiguous row."""
        return np.ascontiguousarray(self.h.corner_receiver.transpose(0, 2, 1)).reshape(-1, 4)

    def reset_counts(self):
        """Start a solve's statistics (rows computed, their time, rays skipped) from zero."""
        self.computed = 0
        self.seconds = 0.0
        self.rays_skipped = 0

    def close(self):
        """Stop the worker threads (the store can still be read)."""
        if self.pool is not None:
            self.pool.shutdown(wait=False)
            self.pool = None

    def gather_rows(self, patches, receivers, corners=False):
        """Rows of ``patches`` restricted to ``receivers`` (not cached): for a final gather.
        ``corners``: every entry on its element's corners (see :meth:`_far_field`)."""
        if self.pool is not None and len(patches) > 1:
            halves = [patches[0::2], patches[1::2]]
            rngs = self.rng.spawn(2)
            out = {}
            for part in self.pool.map(lambda a: self._compute(a[0], a[1], receivers, corners),
                                      zip(halves, rngs)):
                out.update(part)
        else:
            out = self._compute(patches, self.rng, receivers, corners)
        return [out[int(p)] for p in patches]

    def get(self, patches):
        """Rows of ``patches``: cached, or computed (split over two threads when there are
        several — the numpy and Embree work releases the GIL)."""
        missing = np.array([p for p in patches if p not in self.cache], np.int64)
        fresh = {}
        if len(missing):
            t0 = time.perf_counter()
            if self.pool is not None and len(missing) > 1:
                halves = [missing[0::2], missing[1::2]]
                rngs = self.rng.spawn(2)
                for part in self.pool.map(lambda a: self._compute(*a), zip(halves, rngs)):
                    fresh.update(part)
            else:
                fresh = self._compute(missing, self.rng)
            for p, row in fresh.items():
                if p not in self.counted:   # Σ_p F_r→p so far, for the strict invariant
                    self.counted.add(p)
                    self.f_sum += np.bincount(row[0], row[2], minlength=self.h.n_receivers)
                    self.f_sum += np.bincount(row[3], row[5].reshape(-1, 4).sum(axis=1),
                                              minlength=self.h.n_receivers)
                size = sum(x.nbytes for x in row)
                if self.bytes + size <= self.budget:
                    self.cache[p] = row
                    self.bytes += size
            self.computed += len(missing)
            self.seconds += time.perf_counter() - t0
        out = []
        for p in patches:
            row = self.cache.get(p) or fresh[p]
            out.append(row)
        return out

    def full_rows(self, patches):
        """Rows of ``patches`` to every receiver, not cached (the full-matrix solvers keep them
        in their matrix), timed and counted like :meth:`get`'s."""
        t0 = time.perf_counter()
        got = self.gather_rows(patches, None)
        self.seconds += time.perf_counter() - t0
        self.computed += len(got)
        return got

    def _expand(self, shooters, s_loc):
        """(pair, element) entries for pairs: every element of each pair's patch."""
        patches = shooters[s_loc]
        counts = self.patch_start[patches + 1] - self.patch_start[patches]
        pair = np.repeat(np.arange(len(s_loc)), counts)
        offs = np.arange(len(pair)) - np.repeat(np.cumsum(counts) - counts, counts)
        elem = self.patch_order[np.repeat(self.patch_start[patches], counts) + offs]
        return pair, elem, counts

    def _pair_clear(self, receivers, elements):
        """(k,) bool: receiver and shooter element lie on planes between which nothing stands."""
        if self.clear is None:
            return np.zeros(len(receivers), bool)
        a = self.face_plane[self.r_face[receivers]]
        b = self.face_plane[self.h.element_face[elements]]
        return (a >= 0) & (b >= 0) & self.clear[np.maximum(a, 0), np.maximum(b, 0)]

    def _pull_back(self, origins, points):
        """Shadow-ray targets: ``points`` on a shooter moved back towards the ray's origin by the
        ray offset (see :func:`move_toward`)."""
        return move_toward(points, origins, self.offset)

    def _visible(self, origins, targets, clear):
        """Segment visibility, casting rays only where the pair is not known to be clear."""
        seen = np.ones(len(origins), bool)
        todo = np.flatnonzero(~clear)
        if len(todo):
            seen[todo] = self.caster.visible(origins[todo], targets[todo])
        self.rays_skipped += len(origins) - len(todo)
        return seen

    def _corners_seen(self, receivers, elements):
        """(n, 4) bool: each receiver sees its element's corners, a hair inside them (a
        triangle's fourth repeats its first)."""
        h = self.h
        poly = self.element_polygon[elements]                               # (n, 4, 3)
        nv = h.element_nverts[elements]
        centre = np.where((nv == 4)[:, None], poly.mean(axis=1), poly[:, :3].mean(axis=1))
        pts = poly + 0.01 * (centre[:, None] - poly)
        org = np.repeat(self.r_origin[receivers], 4, axis=0)
        return self._visible(org, self._pull_back(org, pts.reshape(-1, 3)),
                             np.repeat(self._pair_clear(receivers, elements), 4)).reshape(-1, 4)

    def _trace_elements(self, n_s, r_idx, s_loc, pair, elem, per_elem, rng, corners=False):
        """Cast ``per_elem`` stratified rays from each pair's receiver into each element entry.

        Returns per entry: visible rays, rays, Σ w·visible and Σ w, with w the point-to-point
        kernel cosθr·cosθs/r² of each ray (a ratio estimator of the occluded form factor); with
        ``corners``, also (n, 4) Σ w·visible·b, b the ray's target's weights on the element's
        corners (where the visible part of the element lies: see :meth:`_far_field`).
        """
        h = self.h
        k = int(per_elem)
        n = len(pair)
        rr = r_idx[pair]
        base = stratified_unit_square(k, rng)
        uv = _wrapped(base[None] + rng.random((n, 1, 2)))
        # The samples' corner weights (sample_polygons' own), kept for ``corners``.
        b = sample_weights(h.element_nverts[elem] == 4, uv)                    # (n, k, 4)
        pts = b @ self.element_polygon[elem]
        ns = n_s[s_loc[pair]]
        org = np.repeat(self.r_origin[rr], k, axis=0)
        tgt = self._pull_back(org, pts.reshape(-1, 3))
        seen = self._visible(org, tgt, np.repeat(self._pair_clear(rr, elem), k))
        d = tgt - org
        nr = np.repeat(self.r_normal[rr], k, axis=0)
        w = (np.maximum(np.einsum("ij,ij->i", d, nr), 0.0)
             * np.maximum(-np.einsum("ij,ij->i", d, np.repeat(ns, k, axis=0)), 0.0)
             / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300) ** 2)
        out = (seen.reshape(n, k).sum(axis=1), np.full(n, float(k)),
               (w * seen).reshape(n, k).sum(axis=1), w.reshape(n, k).sum(axis=1))
        if corners:
            out += (np.einsum("nk,nkc->nc", (w * seen).reshape(n, k), b),)
        return out

    def ray_table(self, receivers, rays, seed_salt=11):
        """Monte Carlo form factors by ray casting from the receivers (Malley's method): ``rays``
        stratified cosine-weighted rays per receiver; F_r→e is the share that first hits element
        e. Bounded and energy-conserving (a receiver's row sums to the share of its rays that hit
        anything); cost and memory linear in the receivers.

        Returns
        -------
        recv : (n,) int32, elem : (n,) int32, val : (n,) float32 — sorted by receiver
        """
        h = self.h
        n = int(rays)
        rng = np.random.default_rng(self.settings.seed + seed_salt)
        E0 = h.n_elements // 2
        recv_all, elem_all, val_all = [], [], []
        chunk = max(1, (1 << 20) // n)
        for a in range(0, len(receivers), chunk):
            rr = receivers[a:a + chunk]
            base = stratified_unit_square(n, rng)
            uv = _wrapped(base[None] + rng.random((len(rr), 1, 2)))         # (k, n, 2)
            dirs = _cosine_directions(uv, self.r_normal[rr]).reshape(-1, 3)
            org = np.repeat(self.r_origin[rr], n, axis=0)
            prim, t = self.caster.intersect(org, dirs)
            hit = np.flatnonzero(prim >= 0)
            face = self.prim_face[prim[hit]]
            side = (np.einsum("ij,ij->i", dirs[hit], h.grid.normal[face]) > 0).astype(np.int64)
            # A face of one element needs no search (most faces of a large, finely modelled scene).
            e0 = np.where(self.face_single[face], h.face_elements[face], -1)
            look = np.flatnonzero(~self.face_single[face])
            if len(look):
                pts = org[hit[look]] + dirs[hit[look]] * t[hit[look], None]
                e0[look], _ = h.locate(face[look], h.grid.world_to_lattice(face[look], pts))
            ok = e0 >= 0
            r_of = (hit[ok] // n + a).astype(np.int64)                    # index into receivers
            e_of = e0[ok] + side[ok] * E0
            key, count = np.unique(r_of * h.n_elements + e_of, return_counts=True)
            recv_all.append(receivers[key // h.n_elements].astype(np.int32))
            elem_all.append((key % h.n_elements).astype(np.int32))
            val_all.append((count / n).astype(np.float32))
        if not recv_all:
            return np.zeros(0, np.int32), np.zeros(0, np.int32), np.zeros(0, np.float32)
        return np.concatenate(recv_all), np.concatenate(elem_all), np.concatenate(val_all)

    def ray_openness(self, receivers, rays, seed_salt=17):
        """Four (len(receivers),) shares of ``rays`` cosine-weighted rays from each receiver: of
        those that hit a surface's front or leave the scene (low for a receiver enclosed by
        backs — the floor under a block, the inside of a closed object — which no light can
        reach), of those that hit anything (0 for a wall's outer side: nothing to gather), of
        those that hit a face that does not emit (0 for a ceiling's top side round its lamp:
        its light only meets the lamp, or leaves), and the first again with an emitting back
        counted as a back (low inside a luminaire's housing closed by its two-sided panel,
        whose light nobody outside sees)."""
        h = self.h
        n = int(rays)
        rng = np.random.default_rng(self.settings.seed + seed_salt)
        out = np.zeros(len(receivers))
        hits = np.zeros(len(receivers))
        lands = np.zeros(len(receivers))
        sealed = np.zeros(len(receivers))
        F = len(h.grid.corners)
        emits = h.patch_emission.max(axis=1) > 0
        face_emits = np.bincount(h.patch_face[emits], minlength=F) > 0
        # A face whose back emits (a two-sided lamp) is a light seen from there, not the inside
        # of an enclosure: the ceiling right above such a lamp is open.
        back_emits = np.bincount(h.patch_face[emits & (h.patch_side == 1)], minlength=F) > 0
        chunk = max(1, (1 << 20) // n)
        for a in range(0, len(receivers), chunk):
            rr = receivers[a:a + chunk]
            uv = _wrapped(stratified_unit_square(n, rng)[None] + rng.random((len(rr), 1, 2)))
            dirs = _cosine_directions(uv, self.r_normal[rr]).reshape(-1, 3)
            prim, _ = self.caster.intersect(np.repeat(self.r_origin[rr], n, axis=0), dirs)
            face = self.prim_face[np.maximum(prim, 0)]
            any_back = (prim >= 0) & (np.einsum("ij,ij->i", dirs, h.grid.normal[face]) > 0)
            back = any_back & ~back_emits[face]
            out[a:a + len(rr)] = 1.0 - back.reshape(len(rr), n).mean(axis=1)
            sealed[a:a + len(rr)] = 1.0 - any_back.reshape(len(rr), n).mean(axis=1)
            hits[a:a + len(rr)] = (prim >= 0).reshape(len(rr), n).mean(axis=1)
            lands[a:a + len(rr)] = ((prim >= 0) & ~face_emits[face]).reshape(len(rr), n).mean(axis=1)
        return out, hits, lands, sealed

    def ray_corner_table(self, receivers, rays, live=None, seed_salt=11, bubble=None):
        """:meth:`ray_table` to the points the rays hit instead of whole elements: each hit
        spreads its 1/rays over the corners of the element it hits by their interpolation
        weights there, so a receiver gathers the radiance where its rays land (next to a block's
        base, on a lamp's hot spot) rather than the element's mean.

        Returns
        -------
        list of (row, start, col, val, contact, reach, bubble), one per chunk of receivers, in
        order (CSR:
        entries ``start[i]`` up to the next start belong to ``row[i]``):
        row : (k,) int32 — positions in ``receivers`` of the gathering receivers
        start : (k,) int64 — their first entries
        col : (n,) int32 — the receiver (an element corner) whose radiance an entry gathers
        val : (n,) float32 — its weight
        contact : (chunk,) int32 — each receiver's rays that met another surface where they
            start, in one of its elements (see :meth:`contact_gather`)
        reach : (chunk,) float64 — Σ 1/t over each receiver's hits (t the hit's distance)
        bubble : None, or with ``bubble`` (E,) bool (elements, side-specific: those that carry a
            bubble, see :func:`_bubble_light`) a CSR (row, start, col, val) of the same rows'
            hits on them: col the element, val Σ its bubble function where they land / rays

        ``live`` (R,) bool: corners light can reach. A hit spreads its weight over the corners of
        its element on the gathering receiver's side (when it has any): seen from the room, the
        visible part of a floor element that runs under a block is lit like its open corners, not
        darkened by the enclosed ones; seen from under the block, it is dark like them.
        """
        n = int(rays)
        chunk = max(1, (1 << 18) // n)
        if self.pool is not None:
            # As many chunks for each thread (three chunks on two threads take two chunks' time).
            count = -(-len(receivers) // chunk)
            count += count % 2
            chunk = max(1, -(-len(receivers) // max(count, 1)))
        starts = list(range(0, len(receivers), chunk))
        rngs = np.random.default_rng(self.settings.seed + seed_salt).spawn(len(starts))

        def part(a, rng):
            return self._corner_table_part(receivers[a:a + chunk], a, n, live, rng, bubble)

        # Chunks on both threads (numpy and Embree release the GIL), each with its own stream;
        # kept as parts (concatenating would hold the table twice at the peak).
        if self.pool is not None and len(starts) > 1:
            return list(self.pool.map(part, starts, rngs))
        return [part(a, g) for a, g in zip(starts, rngs)]

    def _hit_corners(self, org, dirs):
        """Where rays ``org`` + t·``dirs`` (float32 directions) land: ``(hit, t, face, side,
        element, col, wts)`` for the rays that hit — their indices (k,), distances (k,), faces,
        the side met (1: the back), the side-0 element (−1: a point off its face), the receivers
        at that element's corners on that side (k, 4; −1: none) and their interpolation weights
        there (k, 4)."""
        h = self.h
        R0 = h.n_receivers // 2
        scene = self.leaf_scene
        if scene is None:
            prim, t, bu, bv = self.caster.intersect(org, dirs, barycentric=True)
        else:
            prim, t, bu, bv = scene[0].intersect(org, dirs, barycentric=True)
            self.caster.rays_cast += len(org)
        t_face, t_second, t_cols, t_element, t_bilinear, t_look = self._prim_table
        hit = np.flatnonzero(prim >= 0)
        p = prim[hit]
        face, second = t_face[p], t_second[p]
        side = (np.einsum("ij,ij->i", dirs[hit], self._normal32[face]) > 0).astype(np.int64)
        u, v = bu[hit].astype(np.float64), bv[hit].astype(np.float64)
        col = t_cols[2 * p + side]                                          # (k, 4)
        element = t_element[p]
        wts = np.empty((len(hit), 4))
        # A hit on an element's own triangle: a quad's weights bilinear, from the hit's place in
        # the element's unit square (Embree's barycentrics of a hair outside its triangle kept
        # on it); elsewhere its triangle's barycentrics.
        quad = t_bilinear[p]
        q, b = np.flatnonzero(quad), np.flatnonzero(~quad)
        if len(q):
            uq, vq = clamped_barycentrics(u[q], v[q])
            sq = second[q]
            wts[q] = bilinear_weights(np.where(sq, uq, uq + vq), np.where(sq, uq + vq, vq))
        if len(b):
            ub, vb, sb = u[b], v[b], second[b]
            zero = np.zeros_like(ub)
            wts[b] = np.stack([1 - ub - vb, np.where(sb, zero, ub), np.where(sb, ub, vb),
                               np.where(sb, vb, zero)], axis=1)
        look = np.flatnonzero(t_look[p])
        if len(look):
            pts = org[hit[look]] + dirs[hit[look]] * t[hit[look], None]
            lat = h.grid.hit_to_lattice(face[look], second[look], u[look], v[look], pts)
            e0, wl = h.locate(face[look], lat)
            found = e0 >= 0
            col[look] = np.where(found[:, None], h.element_vertices[np.maximum(e0, 0)]
                                 + (side[look] * R0)[:, None], -1)
            wts[look] = np.where(found[:, None], wl, 0.0)
            element[look] = e0
        return hit, t[hit], face, side, element, col, wts

    @staticmethod
    def _live_weights(col, wts, mine, live):
        """``wts`` re-spread over the corners on the gathering receiver's side of the
        discontinuity (``mine`` (k,) bool: it is open; ``live`` (R,) bool per corner): open ones
        for an open receiver, enclosed ones for an enclosed one (so no light leaks in)."""
        same = live[np.maximum(col, 0)] == mine[:, None]
        # Only hits with a corner on the other side change (four columns and-ed or added: a
        # reduction over a short last axis is several times slower).
        mixed = np.flatnonzero(~(same[:, 0] & same[:, 1] & same[:, 2] & same[:, 3]))
        if not len(mixed):
            return wts
        w = wts[mixed]
        lw = w * same[mixed]
        total = w[:, 0] + w[:, 1] + w[:, 2] + w[:, 3]
        live_total = lw[:, 0] + lw[:, 1] + lw[:, 2] + lw[:, 3]
        out = wts.copy()
        out[mixed] = np.where((live_total > 0)[:, None],
                              lw * (total / np.where(live_total > 0, live_total, 1.0))[:, None], w)
        return out

    def _off_edges(self, element, points):
        """(k,) bool: ``points`` on side-0 ``element`` s lie inside them, not on their edges
        (farther than :data:`_CONTACT_EDGE` × the element's size from every edge)."""
        h = self.h
        poly = self.element_polygon[element]                                # (k, 4, 3)
        b = np.roll(poly, -1, axis=1)
        tri = h.element_nverts[element] == 3
        b[tri, 2] = poly[tri, 0]
        d = b - poly
        s = np.clip(np.einsum("kmj,kmj->km", points[:, None, :] - poly, d)
                    / np.maximum(np.einsum("kmj,kmj->km", d, d), 1e-300), 0.0, 1.0)
        gap = np.linalg.norm(points[:, None, :] - (poly + s[..., None] * d), axis=2)
        gap[tri, 3] = np.inf
        return gap.min(axis=1) > _CONTACT_EDGE * np.sqrt(h.element_area[element])

    def _contact_count(self, org, dirs, hit, t, element, col, wts, n, k):
        """(k,) int32: of each receiver's ``n`` rays (rays ``org`` + t·``dirs``, hits as
        :meth:`_hit_corners` gives them), those that meet another surface right where they
        start, in one of its elements — a block's base on the floor: inside the element (no
        corners along the base), or near a corner inside its face (not inset: the elements
        around it on every side) — where an edge of the floor's elements runs along the base,
        its corners there are shared with the floor under the block, and their light (a point
        on the base line, its shadow rays grazing the block's side) is not the lit floor's
        beside it. Not near a face's own edge, as where two walls meet: its corners, inset into
        their face, show the light along the line."""
        near = np.flatnonzero((t < _CONTACT_REACH * self.h.diagonal) & (element >= 0))
        inside = self._off_edges(element[near], org[hit[near]] + dirs[hit[near]] * t[near, None])
        c = col[near]
        shared = ((c >= 0) & self.uninset[np.maximum(c, 0)] & (wts[near] > 0.25)).any(axis=1)
        return np.bincount(hit[near[inside | shared]] // n, minlength=k).astype(np.int32)

    def _emitter_direct(self, pts, normal, emitters, rng):
        """(k, p): the direct light of each of ``emitters`` at points ``pts`` (k, 3) facing
        ``normal``, per unit emission — analytic form factor × the share of
        :data:`_CONTACT_LIGHT_SAMPLES` shadow rays that reach the patch."""
        h = self.h
        k = _CONTACT_LIGHT_SAMPLES
        origin = pts + normal * self.offset
        out = np.zeros((len(pts), len(emitters)))
        for i, pch in enumerate(emitters):
            poly = np.broadcast_to(h.patch_polygon[pch], (len(pts),) + h.patch_polygon[pch].shape)
            ff = point_polygon_form_factor(pts, normal, poly)
            # (Only in front of the emitting side: a panel emitting both ways is two patches.)
            front = (pts - h.patch_polygon[pch].mean(axis=0)) @ h.patch_normal[pch] > 0
            lit = np.flatnonzero((ff > 0) & front)
            if not len(lit):
                continue
            suv = _wrapped(stratified_unit_square(k, rng)[None] + rng.random((len(lit), 1, 2)))
            tgt = sample_polygons(h.patch_polygon[[pch] * len(lit)],
                                  h.patch_is_quad[[pch] * len(lit)], suv).reshape(-1, 3)
            o = np.repeat(origin[lit], k, axis=0)
            seen = self.caster.visible(o, self._pull_back(o, tgt)).reshape(-1, k).mean(axis=1)
            out[lit, i] = ff[lit] * seen
        return out

    def bubble_direct(self, emitters, em_rows, rep_of, elements):
        """The emitters' direct light at the centres of ``elements`` (k,) (side-specific) for
        their bubbles (:func:`_bubble_light`), per unit emission: analytic form factor × the share
        of :data:`_BUBBLE_LIGHT_SAMPLES` shadow rays that reach the patch — only for the pairs
        whose element has a corner in the emitter's row ``em_rows[p]`` (rows to the receiver
        clusters' representatives; ``rep_of`` (R,) each receiver's).

        Returns (element, patch, unit): (m,) the pairs' positions in ``elements``, their emitting
        patches (by id: a relight may turn one off) and their direct light; None past
        :data:`_BUBBLE_MAX_RAYS` shadow rays."""
        h = self.h
        ev = h.element_vertices[elements]
        # (representative corner, element) pairs, sorted by the corner.
        corner = np.where(self.w[elements] > 0, rep_of[ev], -1).ravel()
        owner = np.repeat(np.arange(len(elements)), 4)
        keep = corner >= 0
        corner, owner = corner[keep], owner[keep]
        order = np.argsort(corner, kind="stable")
        corner, owner = corner[order], owner[order]
        start = np.searchsorted(corner, np.arange(h.n_receivers + 1))
        pairs = []
        for p in emitters:
            row = em_rows[int(p)]
            recv = np.unique(np.concatenate([row[0], row[3]]).astype(np.int64))
            lo, hi = start[recv], start[recv + 1]
            count = hi - lo
            idx = np.repeat(lo - np.cumsum(count) + count, count) + np.arange(int(count.sum()))
            pairs.append(np.unique(owner[idx]))
        if sum(len(e) for e in pairs) * _BUBBLE_LIGHT_SAMPLES > _BUBBLE_MAX_RAYS:
            return None
        poly = self.element_polygon[elements]
        centre = np.where((h.element_nverts[elements] == 4)[:, None], poly.mean(axis=1),
                          poly[:, :3].mean(axis=1))
        normal = self.r_normal[ev[:, 0]]
        rng = np.random.default_rng(self.settings.seed + 37)
        unit = [self._emitter_direct(centre[e], normal[e], [p], rng)[:, 0]
                for e, p in zip(pairs, emitters)]
        patch = np.repeat(np.asarray(emitters, np.int64), [len(e) for e in pairs])
        return (np.concatenate(pairs).astype(np.int64) if pairs else np.zeros(0, np.int64),
                patch, np.concatenate(unit) if unit else np.zeros(0))

    def bright_light_bubbles(self, lights, elements, refine=True):
        """The Blender ``lights``' direct light (per unit power) at the centres and at the corners
        of ``elements`` (k,) (side-specific), for their bubbles (:func:`_bright_bubble` on the
        bright surfaces, :func:`_light_bubbles_that_count` on the table's elements): (centre
        (k, l), corners (k, 4, l); a triangle's fourth
        corner repeats its first), in one sampling — the same light samples at a centre and at
        its corners, so that a bubble is the light's curvature, not the noise of two samplings.
        ``refine``: penumbra points measured again (:func:`lights.direct_irradiance`).
        """
        h = self.h
        ev = h.element_vertices[elements]
        corners, inverse = np.unique(ev, return_inverse=True)
        poly = self.element_polygon[elements]
        centre = np.where((h.element_nverts[elements] == 4)[:, None], poly.mean(axis=1),
                          poly[:, :3].mean(axis=1))
        pts = np.concatenate([centre, self.r_point[corners]])
        normals = np.concatenate([self.r_normal[ev[:, 0]], self.r_normal[corners]])
        unit = lights_irradiance(lights, pts, normals, self.caster, self.offset,
                                 int(self.settings.light_samples),
                                 np.random.default_rng(self.settings.seed + 43),
                                 far=10.0 * h.diagonal, per_light=True, refine=refine)
        k = len(elements)
        return unit[:k], unit[k:][inverse.reshape(ev.shape)]

    def _corner_table_part(self, rr, a, n, live, rng, bubble=None):
        """One chunk of :meth:`ray_corner_table`: receivers ``rr``, the first at position ``a``."""
        h = self.h
        R = h.n_receivers
        # One lattice, shifted at random for each receiver (randomised quasi-Monte Carlo):
        # 31 % less noise than jittered strata at 256 rays on the Cornell box.
        # In float32, as Embree takes them (three times faster than float64 here).
        uv = _wrapped(_lattice(n).astype(np.float32)[None]
                      + rng.random((len(rr), 1, 2)).astype(np.float32))
        dirs = _cosine_directions(uv, self.r_normal[rr]).reshape(-1, 3)
        org = np.repeat(self.g_origin[rr], n, axis=0)
        hit, t, face, side, element, col, wts = self._hit_corners(org, dirs)
        contact = self._contact_count(org, dirs, hit, t, element, col, wts, n, len(rr))
        mine = hit // n                                   # the hits' rows in the chunk
        # Σ 1/t over each receiver's hits (its rays' harmonic mean distance: see _smoothing).
        reach = np.bincount(mine, 1.0 / np.maximum(t, 1e-9 * self.h.diagonal),
                            minlength=len(rr))
        bubble_part = None
        if bubble is not None:
            # Each hit on an element with a bubble: the bubble's value where it lands (its
            # corner weights as they come, before any re-spreading).
            es = np.where(element >= 0, element + side * (h.n_elements // 2), 0)
            on = np.flatnonzero((element >= 0) & bubble[es])
            b = bubble_weights(h.element_nverts[element[on]] == 4, wts[on])
            pos = b > 0
            bubble_part = _row_sums((mine[on] * h.n_elements + es[on])[pos], b[pos],
                                    h.n_elements, len(rr), a, n)
        if live is not None:
            wts = self._live_weights(col, wts, live[rr[mine]], live)
        keep = (col >= 0) & (wts > 0)
        # (row in the chunk, corner) → one integer, in row order
        corner_part = _row_sums((mine[:, None] * R + col)[keep], wts[keep], R, len(rr), a, n)
        return corner_part + (contact, reach, bubble_part)

    def contact_gather(self, positions, receivers, emitters, live, lights=None, environment=None):
        """The colour-free part of :func:`_contact_correction` for ``receivers`` (n,) on contact
        lines (at ``positions`` in the clusters' representatives): each casts
        :data:`_CONTACT_RAYS` cosine-weighted rays, and those that hit within
        :data:`_CONTACT_NEAR` × the diagonal — the floor right at a block's base, whose light the
        floor's corners a few centimetres away do not show — are kept with the emitters' direct
        light at the point they hit and at the corners of the element they hit (analytic form
        factors, :data:`_CONTACT_LIGHT_SAMPLES` shadow rays to each emitting patch).

        Returns a dict of arrays: ``positions`` (n,); ``near_row`` (m,): the receiver of each
        near hit; ``near_col`` / ``near_wts`` (m, 4): the corners and weights of the element it
        lands in; ``near_direct`` (m, p): the direct light of each of ``emitters`` there, per
        unit emission; ``corners`` (u,), ``corner_direct`` (u, p): the same at those corners;
        with Blender ``lights``, ``near_light`` (m, l) and ``corner_light`` (u, l): their
        irradiance per unit power there (:data:`_CONTACT_LIGHT_SAMPLES` shadow rays each; the
        world's map ``environment``, as the bake's direct light has it).
        """
        h = self.h
        n = _CONTACT_RAYS
        rng = np.random.default_rng(self.settings.seed + 29)
        uv = _wrapped(_lattice(n).astype(np.float32)[None]
                      + rng.random((len(receivers), 1, 2)).astype(np.float32))
        dirs = _cosine_directions(uv, self.r_normal[receivers]).reshape(-1, 3)
        org = np.repeat(self.r_origin[receivers], n, axis=0)
        hit, t, face, side, element, col, raw = self._hit_corners(org, dirs)
        wts = self._live_weights(col, raw, live[receivers[hit // n]], live)
        emits = h.receiver_emission.max(axis=1) > 0
        # (An emitter's own face: its light is its emission, not what falls on it.)
        j = np.flatnonzero((t < _CONTACT_NEAR * h.diagonal) & (element >= 0)
                           & (col >= 0).all(axis=1) & ~emits[np.maximum(col[:, 0], 0)])
        pts = org[hit[j]] + dirs[hit[j]] * t[j, None]
        normal = h.grid.normal[face[j]] * np.where(side[j] == 1, -1.0, 1.0)[:, None]
        corners = np.unique(col[j])
        out = {}
        if lights is not None and len(lights):
            def unit(points, normals):
                return lights_irradiance(lights, points, normals, self.caster, self.offset,
                                         _CONTACT_LIGHT_SAMPLES, rng, far=10.0 * h.diagonal,
                                         per_light=True, world_samples=_CONTACT_LIGHT_SAMPLES,
                                         environment=environment)
            out = {"near_light": unit(pts, normal),
                   "corner_light": unit(self.r_point[corners], self.r_normal[corners])}
        return {**out, "positions": np.asarray(positions, np.int64),
                "near_row": (hit[j] // n).astype(np.int64), "near_col": col[j],
                "near_wts": wts[j], "emitters": np.asarray(emitters),
                "near_element": element[j] + side[j] * (h.n_elements // 2),
                "near_bubble": bubble_weights(h.element_nverts[element[j]] == 4, raw[j]),
                "near_direct": self._emitter_direct(pts, normal, emitters, rng),
                "corners": corners,
                "corner_direct": self._emitter_direct(self.r_point[corners],
                                                      self.r_normal[corners], emitters, rng)}

    def _mc_table(self, receivers):
        """:meth:`ray_table` with ``16 × visibility_samples`` rays per receiver, as (receiver,
        element, F, patch starts) sorted by the element's patch (the MONTE_CARLO rows)."""
        h = self.h
        recv, elem, val = self.ray_table(receivers, 16 * int(self.settings.visibility_samples))
        recv, elem, val = recv.astype(np.int64), elem.astype(np.int64), val.astype(np.float64)
        order = np.argsort(h.element_patch[elem], kind="stable")
        recv, elem, val = recv[order], elem[order], val[order]
        starts = np.searchsorted(h.element_patch[elem], np.arange(h.n_patches + 1))
        return recv, elem, val, starts

    def _compute_monte_carlo(self, shooters, receivers=None):
        key = "all" if receivers is None else "subset"
        if self._mc.get(key) is None:
            cand = (np.arange(self.h.n_receivers) if receivers is None
                    else np.asarray(receivers, np.int64))
            self._mc[key] = self._mc_table(cand)
        recv, elem, val, starts = self._mc[key]
        empty = np.zeros(0, np.int32)
        fresh = {}
        for p in np.asarray(shooters, np.int64):
            a, b = starts[p], starts[p + 1]
            fresh[int(p)] = (recv[a:b].astype(np.int32), elem[a:b].astype(np.int32),
                             val[a:b].astype(np.float64), empty, empty, np.zeros(0, np.float64))
        return fresh

    def _near_field(self, shooters, n_s, r_idx, s_loc, rng):
        """Near pairs at element level, with adaptive sub-polygons.

        Each element of a near patch is split into sub-polygons; those whose analytic form
        factor exceeds ``_NEAR_SPLIT_F`` are split again (up to ``_NEAR_DEPTH`` times), so the
        part of the element right next to the receiver — a sliver in front of a block standing on
        the floor, which holds half of the receiver's hemisphere — is resolved by its own ray.
        Every leaf shoots the unshot radiance interpolated from its element's corners.

        Returns (pair index (n,), element (n,), corner coefficients (n, 4)): the pair gathers
        Σ_c coeff_c · ΔL(element corner c).
        """
        h = self.h
        pair, elem, _ = self._expand(shooters, s_loc)
        if len(pair) == 0:
            return pair, elem, np.zeros((0, 4))
        quad_child, tri_child = _CHILD_TEMPLATES
        is_q_entry = h.element_nverts[elem] == 4
        # Leaves: entry index and parameter-space corners (quads: (u, v); triangles: (a, b)).
        entry = np.arange(len(pair))
        param = np.where(is_q_entry[:, None, None], _UNIT_QUAD[None], _UNIT_TRI[None])
        coeff = np.zeros((len(pair), 4))
        for depth in range(_NEAR_DEPTH + 1):
            is_q = is_q_entry[entry]
            world = _map_param(self.element_polygon[elem[entry]], is_q, param)
            rr = r_idx[pair[entry]]
            fk = np.empty(len(entry))
            for a0 in range(0, len(entry), _PAIR_CHUNK):
                b0 = min(a0 + _PAIR_CHUNK, len(entry))
                fk[a0:b0] = point_polygon_form_factor(self.r_point[rr[a0:b0]], self.r_normal[rr[a0:b0]],
                                                      world[a0:b0])
            split = (fk > _NEAR_SPLIT_F) & (depth < _NEAR_DEPTH)
            leaf = np.flatnonzero(~split & (fk > 0))
            if len(leaf):
                # The form factor counts only the part of a leaf in front of the receiver's tangent
                # plane (a floor leaf half under the block face a receiver sits on), so the shadow
                # ray must aim there: the first of 4 candidates in front, else the leaf's highest
                # corner.
                uv = rng.random((len(leaf), 4, 2))
                cand = sample_polygons(world[leaf], is_q[leaf], uv)               # (n, 4, 3)
                pr = self.r_point[rr[leaf]]
                nr = self.r_normal[rr[leaf]]
                height = np.einsum("nkj,nj->nk", cand - pr[:, None], nr)
                front = height > self.eps
                pick = np.argmax(front, axis=1)
                tgt = cand[np.arange(len(leaf)), pick]
                none = ~front.any(axis=1)
                if none.any():
                    corners = world[leaf][none]
                    hc = np.einsum("nkj,nj->nk", corners - pr[none][:, None], nr[none])
                    tgt[none] = corners[np.arange(none.sum()), np.argmax(hc, axis=1)]
                tgt = self._pull_back(self.r_origin[rr[leaf]], tgt)
                clear = self._pair_clear(rr[leaf], elem[entry[leaf]])
                seen = self._visible(self.r_origin[rr[leaf]], tgt, clear).astype(np.float64)
                # A leaf that still holds a large form factor (next to a shared edge at a sharp
                # angle, where the depth limit stops the split) must not hang on one ray: all its
                # candidates in front get one, and the leaf takes their visible fraction.
                big = np.flatnonzero((fk[leaf] > 4 * _NEAR_SPLIT_F) & (front.sum(axis=1) > 1))
                if len(big):
                    fr = front[big]
                    org = np.repeat(self.r_origin[rr[leaf[big]]], 4, axis=0)
                    t4 = self._pull_back(org, cand[big].reshape(-1, 3))
                    vis = self._visible(org, t4, np.repeat(clear[big], 4) | ~fr.ravel()).reshape(-1, 4)
                    seen[big] = (vis & fr).sum(axis=1) / fr.sum(axis=1)
                centre = np.where(is_q[leaf, None], param[leaf].mean(axis=1), param[leaf, :3].mean(axis=1))
                u, v = centre[:, 0], centre[:, 1]
                wq = np.stack([(1 - u) * (1 - v), u * (1 - v), u * v, (1 - u) * v], axis=1)
                wt = np.stack([1 - u - v, u, v, np.zeros_like(u)], axis=1)
                wgt = np.where(is_q[leaf, None], wq, wt) * (fk[leaf] * seen)[:, None]
                np.add.at(coeff, entry[leaf], wgt)
            sp = np.flatnonzero(split)
            if len(sp) == 0:
                break
            # Children: 4 per split leaf, in parameter space.
            child_q = _map_param(param[sp], np.ones(len(sp), bool), quad_child, True)  # (n, 4, 4, 2)
            child_t = _map_param(param[sp], np.zeros(len(sp), bool), tri_child, True)
            param = np.where(is_q[sp, None, None, None], child_q, child_t).reshape(-1, 4, 2)
            entry = np.repeat(entry[sp], 4)
        keep = np.flatnonzero(coeff.sum(axis=1) > 0)
        pair, elem, coeff = pair[keep], elem[keep], coeff[keep]
        # Interpolate only from element corners the receiver can see: a corner hidden from it lies
        # across a discontinuity (a floor element running under a block: seen from outside, its
        # corners under the block are hidden; seen from inside the block, its lit corners are).
        if len(pair):
            seen = self._corners_seen(r_idx[pair], elem)
            seen[h.element_nverts[elem] == 3, 3] = False
            total = coeff.sum(axis=1)
            masked = coeff * seen
            # Corner weights of the visible corners, rescaled to carry the whole form factor.
            vis_w = np.where(seen, 1.0, 0.0)
            wsum = masked.sum(axis=1)
            coeff = np.where((wsum > 0)[:, None], masked * (total / np.where(wsum > 0, wsum, 1.0))[:, None],
                             np.where((vis_w.sum(axis=1) > 0)[:, None],
                                      vis_w * (total / np.maximum(vis_w.sum(axis=1), 1))[:, None], 0.0))
            keep = coeff.sum(axis=1) > 0
            pair, elem, coeff = pair[keep], elem[keep], coeff[keep]
        return pair, elem, coeff

    def _compute(self, shooters, rng, receivers=None, corners=False):
        if self.method == "HEMICUBE":
            return self._compute_hemicube(shooters, receivers)
        if self.method == "MONTE_CARLO":
            return self._compute_monte_carlo(shooters, receivers)
        return self._compute_analytic(shooters, rng, receivers, corners)

    def _compute_hemicube(self, shooters, receivers=None):
        """Rows by a hemicube at each shooter's centroid (Cohen, Chen, Wallace, Greenberg 1988):
        rays through the cells give F patch→element; reciprocity gives element→patch, and a
        receiver takes the area-weighted mean of its elements'. The patch shoots its mean unshot
        radiance (one entry per shooter element, weighted by its share of the patch's area)."""
        h = self.h
        shooters = np.asarray(shooters, np.int64)
        cells = hemicube_cells(self.settings.hemicube_resolution)
        poly = h.patch_polygon[shooters]
        n_s = h.patch_normal[shooters]
        centroid = np.where(h.patch_is_quad[shooters, None], poly.mean(axis=1), poly[:, :3].mean(axis=1))
        frames = local_frames(n_s)                                     # rows t, b, n
        origin = centroid + n_s * self.offset
        E0 = h.n_elements // 2
        fresh = {}
        for j, p in enumerate(shooters):
            dirs = cells.directions @ frames[j]                          # (c, 3) world
            prim, t = self.caster.intersect(np.repeat(origin[j][None], len(dirs), 0), dirs)
            hit = prim >= 0
            face = self.prim_face[prim[hit]]
            pts = origin[j] + dirs[hit] * t[hit, None]
            side = (np.einsum("ij,ij->i", dirs[hit], h.grid.normal[face]) > 0).astype(np.int64)
            e0, _ = h.locate(face, h.grid.world_to_lattice(face, pts))
            ok = e0 >= 0
            elem = e0[ok] + side[ok] * E0
            f_pe = np.bincount(elem, cells.delta[hit][ok], minlength=h.n_elements)
            f_pe[h.element_patch == p] = 0.0
            # F_r→p = A_p Σ_{e∋r} w F_p→e / Σ_{e∋r} w A_e.
            acc = np.bincount(h.element_vertices.ravel(), (self.w * f_pe[:, None]).ravel(),
                              minlength=h.n_receivers)
            f_rp = h.patch_area[p] * acc / np.maximum(self.receiver_weight, 1e-300)
            recv = np.flatnonzero(f_rp > 0)
            if receivers is not None:
                recv = np.intersect1d(recv, receivers)
            mine = self.patch_order[self.patch_start[p]:self.patch_start[p + 1]]
            share = h.element_area[mine] / h.element_area[mine].sum()
            rr = np.repeat(recv, len(mine))
            ee = np.tile(mine, len(recv))
            vv = (f_rp[recv][:, None] * share[None, :]).ravel()
            empty = np.zeros(0, np.int32)
            fresh[int(p)] = (rr.astype(np.int32), ee.astype(np.int32), vv.astype(np.float64),
                             empty, empty, np.zeros(0, np.float64))
        return fresh

    def _chunks(self, shooters, s_loc, limit):
        """Slices of pairs (shooter ``s_loc``, in order) whose patches' elements add up to at
        most ``limit`` each (at least one pair per slice)."""
        patches = shooters[s_loc]
        ends = np.cumsum(self.patch_start[patches + 1] - self.patch_start[patches])
        start = 0
        while start < len(s_loc):
            base = ends[start - 1] if start else 0
            stop = max(int(np.searchsorted(ends, base + limit, side="right")), start + 1)
            yield slice(start, stop)
            start = stop

    def _far_field(self, shooters, n_s, r_idx, s_loc, f, k_full, far, rng, corners=False):
        """Far-field entries (pair, element, value) of the pairs ``far``, stratified by the
        patch's elements: one ray per element first; pairs whose rays disagree (a shadow
        boundary) get the shooter's full count on top. Each element then carries its share of
        the occluded form factor, so it shoots its own radiance — a patch that runs under an
        object does not shoot its lit part's light from under the object.

        With ``corners`` the values are (n, 4) coefficients on each element's corners: the
        visible part of an element shoots the radiance interpolated there, not the element's
        mean (a lamp-lit ceiling's hot spot, hidden from the floor by the lamp right under its
        brightest corner, is not shot as if its dim part were hidden as much).
        """
        h = self.h
        pair, elem, counts = self._expand(shooters, s_loc[far])
        hits, n_rays, seen_w, weight, *cw = self._trace_elements(
            n_s, r_idx[far], s_loc[far], pair, elem, 1, rng, corners)
        seen_c = cw[0] if corners else None
        p_hits = np.bincount(pair, hits, minlength=len(far))
        p_rays = np.bincount(pair, n_rays, minlength=len(far))
        k_more = np.maximum(2, -(-k_full[s_loc[far]] // np.maximum(counts, 1)))
        # A pair whose probe rays all agree is taken as wholly lit or hidden — except from an
        # emitter: its probe of one ray per element would miss a penumbra often (a point that
        # sees 70 % of a 4-element light gets 4 visible probes a quarter of the time), which
        # is noise at full strength in the direct light.
        # (A pair between planes that nothing stands between has no penumbra to find.)
        mixed = (p_hits > 0) & (p_hits < p_rays)
        shaded = np.bincount(pair, ~self._pair_clear(r_idx[far][pair], elem),
                             minlength=len(far)) > 0
        # Rows with corner coefficients (ray gathering's bright surfaces: a lamp shade's inside,
        # the ceiling over a lamp) are lights in all but name and are refined as an emitter's
        # rows are, every shaded pair of them: what a wall beside the office's lamp sees of the
        # shade's inside past its rim was 3.5 % off the exact rows (RMS), now 0.6 %; the office
        # 1.79 / 1.84 → 1.60 / 1.65 % off Cycles at 64 samples (two seeds), the boxes 1.06 /
        # 1.26 → 0.82 / 0.89 %, for 4 M rays more on the office, 24 M on the floor plan.
        emitting = (self.emitter[shooters[s_loc[far]]] | corners) & shaded
        if self.emitter_light is not None and emitting.any() and not corners:
            own = f[far] * (h.patch_emission[shooters[s_loc[far]]] @ LUMINANCE)
            emitting &= own >= _EMITTER_SHARE * self.emitter_light[r_idx[far]]
        # Rows with corner coefficients (ray gathering's bright surfaces) refine a mixed pair even
        # when the patch's samples are no more than its elements: one probe a element left the
        # boxes' floor 1.6 % darker at 16 samples than at 64 (4 samples a 4-element patch there),
        # refined 0.2–0.4 %. (Progressive shooting keeps the rule: with it,
        # the boxes came out farther from Cycles, 1.58 → 1.95 %.)
        partial = (mixed | emitting) & ((k_full[s_loc[far]] > counts) | corners)
        if partial.any():
            sel = np.flatnonzero(partial[pair])
            for kk in np.unique(k_more[partial]):
                sub = sel[k_more[pair[sel]] == kk]
                mh, mn, msw, mw, *mc = self._trace_elements(n_s, r_idx[far], s_loc[far],
                                                            pair[sub], elem[sub], kk, rng,
                                                            corners)
                hits[sub] += mh
                n_rays[sub] += mn
                seen_w[sub] += msw
                weight[sub] += mw
                if corners:
                    seen_c[sub] += mc[0]
        # An element of a refined emitter pair whose rays disagree lies in the light's
        # penumbra: measured again with _EMITTER_PENUMBRA × its rays, the new estimate
        # replacing the old (a soft shadow's steps of 1/9 of an element are visible noise).
        pen = emitting[pair] & (hits > 0) & (hits < n_rays)
        # Rays that agree can all miss a sliver of shadow: such an element is re-measured too
        # where its outline disagrees with them.
        agree = np.flatnonzero(emitting[pair] & ~pen)
        for a in range(0, len(agree), _PAIR_CHUNK):
            sub = agree[a:a + _PAIR_CHUNK]
            vis = self._corners_seen(r_idx[far][pair[sub]], elem[sub])
            pen[sub] = (vis != (hits[sub] > 0)[:, None]).any(axis=1)
        pen = np.flatnonzero(pen)
        if len(pen):
            m_all = np.minimum(n_rays[pen] * _EMITTER_PENUMBRA, _EMITTER_PENUMBRA_MAX)
            for kk in np.unique(m_all):
                same = pen[m_all == kk]
                step = max(1, _PENUMBRA_RAYS // int(kk))
                for c in range(0, len(same), step):
                    sub = same[c:c + step]
                    got = self._trace_elements(n_s, r_idx[far], s_loc[far], pair[sub],
                                               elem[sub], int(kk), rng, corners)
                    hits[sub], n_rays[sub], seen_w[sub], weight[sub] = got[:4]
                    if corners:
                        seen_c[sub] = got[4]
        # Each element's part of the patch's kernel integral is its area × its rays' mean
        # kernel (elements of one patch differ in size once subdivision has split some).
        a_e = h.element_area[elem] / np.maximum(n_rays, 1)
        seen_w, weight = seen_w * a_e, weight * a_e
        W = np.bincount(pair, weight, minlength=len(far))
        A_ = np.bincount(pair, h.element_area[elem], minlength=len(far))
        share = np.where(W[pair] > 0, seen_w / np.where(W[pair] > 0, W[pair], 1.0),
                         hits * a_e / np.maximum(A_[pair], 1e-300))
        if corners:
            # The same share, split over the corners by where its visible rays landed.
            # (seen_w already carries a_e; seen_c gets it here)
            split = np.where((seen_w > 0)[:, None],
                             seen_c * (a_e / np.where(seen_w > 0, seen_w, 1.0))[:, None],
                             self.w[elem])
            val = (f[far][pair] * share)[:, None] * split
            keep = val.sum(axis=1) > 0
        else:
            val = f[far][pair] * share
            keep = val > 0
        return far[pair[keep]], elem[keep], val[keep]

    def _reach_maps(self, shooters):
        """Depth maps of what each of ``shooters``' fronts sees, from five origins on it (its
        centre and corners, just inside): ``(origins (s, 5, 3), frames (s, 3, 3), depth (s, 5,
        N, N), near (X, Y, Z) bool)``. A cell's depth is the farthest hit of its own and its
        neighbours' rays (one through each cell's centre; ∞ where a ray leaves the scene);
        ``near`` marks the voxels of :attr:`_voxels` that any of the shooters' rays land in or
        next to, or that lie within _NEAR patch sizes of one. The maps draw no random numbers:
        the same geometry gets the same maps."""
        h = self.h
        N = _REACH_RES
        poly = h.patch_polygon[shooters]
        n_s = h.patch_normal[shooters]
        quad = h.patch_is_quad[shooters]
        centre = np.where(quad[:, None], poly.mean(axis=1), poly[:, :3].mean(axis=1))
        corners = poly + 0.02 * (centre[:, None, :] - poly)
        # A triangle's 4th corner repeats its first.
        origins = np.concatenate([centre[:, None, :], corners], axis=1) + self.offset * n_s[:, None]
        frames = local_frames(n_s)                                   # rows t, b, n
        c = (np.arange(N) + 0.5) * (2.0 / N) - 1.0
        x, y = np.meshgrid(c, c, indexing="ij")                      # [i, j] ↔ (x, y)
        # Lambert's azimuthal equal-area projection, scaled to the unit disc: (x, y) = (t, b) /
        # √(1 + n) for a unit direction (t, b, n) — a cell spans 0.044 rad at the pole, 0.0625
        # at the horizon (Malley's, the cosine-weighted one: 0.031 and ~1 rad).
        rho2 = np.minimum(x * x + y * y, 0.998)
        scale = np.sqrt((2.0 - rho2) / np.maximum(x * x + y * y, 1e-300)) * np.sqrt(rho2)
        local = np.stack([x * scale, y * scale, 1.0 - rho2], axis=-1).reshape(-1, 3)
        dirs = np.einsum("ck,skj->scj", local, frames)               # (s, N², 3)
        o = np.broadcast_to(origins[:, :, None, :], (len(shooters), 5, N * N, 3))
        d = np.broadcast_to(dirs[:, None], o.shape)
        prim, t = self.caster.intersect(o.reshape(-1, 3), d.reshape(-1, 3))
        t = np.where(prim < 0, np.inf, t).reshape(len(shooters), 5, N, N)
        k = _REACH_DILATE
        pad = np.pad(t, ((0, 0), (0, 0), (k, k), (k, k)), mode="edge")
        depth = np.max([pad[:, :, a:a + N, b:b + N] for a in range(2 * k + 1)
                        for b in range(2 * k + 1)], axis=0)
        # The voxels their rays land in, with their neighbours, and those within _NEAR patch
        # sizes of each shooter: only receivers there are candidates. (A ray that leaves the
        # scene passes no receiver; receivers a shooter sees lie where its rays land.)
        lo, v, dims = self._voxels
        hit = prim >= 0
        end = (o.reshape(-1, 3)[hit] + d.reshape(-1, 3)[hit] * t.reshape(-1)[hit, None])
        keys = np.clip(((end - lo) / v).astype(np.int64), 0, dims - 1)
        grid = np.zeros(dims, bool)
        grid[keys[:, 0], keys[:, 1], keys[:, 2]] = True
        for c_, r_ in zip(centre, _NEAR * h.patch_size[shooters]):
            a = np.clip(((c_ - r_ - lo) / v).astype(np.int64), 0, dims - 1)
            b = np.clip(((c_ + r_ - lo) / v).astype(np.int64), 0, dims - 1) + 1
            grid[a[0]:b[0], a[1]:b[1], a[2]:b[2]] = True
        pad = np.pad(grid, 1)
        near = np.zeros_like(grid)
        X, Y, Z = dims
        for a in range(3):
            for b in range(3):
                for c_ in range(3):
                    near |= pad[a:a + X, b:b + Y, c_:c_ + Z]
        return origins, frames, depth, near

    @cached_property
    def _voxels(self):
        """(lo (3,), size, dims (3,)): the grid of _REACH_VOXEL × the scene's diagonal over the
        receivers that :meth:`_reach_maps` marks."""
        lo = self.r_point.min(axis=0)
        v = max(_REACH_VOXEL * self.h.diagonal, 1e-9)
        dims = np.maximum(((self.r_point.max(axis=0) - lo) / v).astype(np.int64) + 1, 1)
        return lo, v, dims

    def _near_voxels(self, maps, cand):
        """``cand`` (receivers) in the voxels that ``maps`` (:meth:`_reach_maps`) mark."""
        lo, v, dims = self._voxels
        keys = np.clip(((self.r_point[cand] - lo) / v).astype(np.int64), 0, dims - 1)
        return cand[maps[3][keys[:, 0], keys[:, 1], keys[:, 2]]]

    def _in_reach(self, maps, shooters, r_idx, s_loc):
        """(p,) bool: which pairs (receiver ``r_idx``, shooter ``s_loc``, sorted by shooter)
        the shooter's depth maps (:meth:`_reach_maps`) see — or that lie within _NEAR patch
        sizes of it. The centre's map first; the corners' for the pairs it does not see."""
        origins, frames, depth, _ = maps
        N = _REACH_RES
        size = self.h.patch_size[shooters]
        quad = self.h.patch_is_quad[shooters]
        slack = _REACH_SLACK * self.h.diagonal
        out = np.zeros(len(r_idx), bool)
        bounds = np.searchsorted(s_loc, np.arange(len(shooters) + 1))
        for j in range(len(shooters)):
            lo, hi = bounds[j], bounds[j + 1]
            if lo == hi:
                continue
            pts = self.r_point[r_idx[lo:hi]]
            todo = np.arange(hi - lo)
            for o in range(5):
                d = pts[todo] - origins[j, o]
                dist = np.sqrt(np.einsum("pj,pj->p", d, d))
                loc = d @ frames[j].T                                      # t, b, n
                u = loc[:, :2] / np.sqrt(np.maximum(dist * (dist + loc[:, 2]), 1e-300))[:, None]
                ij = np.clip(((u + 1.0) * (N / 2.0)).astype(np.int64), 0, N - 1)
                ok = dist <= depth[j, o, ij[:, 0], ij[:, 1]] * (1.0 + _REACH_MARGIN) + slack
                if o == 0:
                    ok |= dist < _NEAR * size[j]
                out[lo + todo[ok]] = True
                todo = todo[~ok]
                if not len(todo) or (o == 3 and not quad[j]):
                    break                  # (a triangle's 4th corner is its first again)
        return out

    def _compute_analytic(self, shooters, rng, receivers=None, corners=False):
        """Hybrid rows of ``shooters``: analytic point-to-polygon form factors × ray-cast
        visibility, far pairs by :meth:`_far_field`, near ones by :meth:`_near_field`. With
        ``corners`` every entry carries coefficients on its element's corners (rows whose far
        entries are empty)."""
        h = self.h
        shooters = np.asarray(shooters, np.int64)
        poly = h.patch_polygon[shooters]                       # (s, 4, 3)
        n_s = h.patch_normal[shooters]                          # (s, 3)
        cand = np.arange(h.n_receivers) if receivers is None else np.asarray(receivers, np.int64)
        maps = self._reach_maps(shooters) if len(cand) >= _REACH_MIN else None
        if maps is not None:
            cand = self._near_voxels(maps, cand)
        # Receiver in front of the shooter's side; shooter partly in front of the receiver.
        d_front = self.r_point[cand] @ n_s.T - np.einsum("sj,sj->s", n_s, poly[:, 0])[None, :]
        ndv = (self.r_normal[cand] @ poly.reshape(-1, 3).T).reshape(len(cand), len(shooters), 4)
        d_back = np.maximum(np.maximum(ndv[..., 0], ndv[..., 1]),
                            np.maximum(ndv[..., 2], ndv[..., 3])) - self.r_ndotp[cand][:, None]
        r_idx, s_loc = np.nonzero((d_front > self.eps) & (d_back > self.eps))
        r_idx = cand[r_idx]
        order = np.argsort(s_loc, kind="stable")
        r_idx, s_loc = r_idx[order], s_loc[order]
        if maps is not None:
            seen = np.flatnonzero(self._in_reach(maps, shooters, r_idx, s_loc))
            r_idx, s_loc = r_idx[seen], s_loc[seen]

        f = np.empty(len(r_idx))
        for a in range(0, len(r_idx), _PAIR_CHUNK):
            b = min(a + _PAIR_CHUNK, len(r_idx))
            f[a:b] = point_polygon_form_factor(self.r_point[r_idx[a:b]], self.r_normal[r_idx[a:b]],
                                               poly[s_loc[a:b]])
        keep = f > 0
        r_idx, s_loc, f = r_idx[keep], s_loc[keep], f[keep]

        k_full = self.samples[shooters]
        centroid = np.where(h.patch_is_quad[shooters, None], poly.mean(axis=1),
                            poly[:, :3].mean(axis=1))
        dist = np.linalg.norm(self.r_point[r_idx] - centroid[s_loc], axis=1)
        near = dist < _NEAR * h.patch_size[shooters][s_loc]
        far = np.flatnonzero(~near)
        # Far field (see _far_field) and near field, each in chunks of pairs whose (pair,
        # element) expansion stays within _EXPAND_CHUNK entries: large patches of many elements
        # over many receivers would not fit in memory at once.
        parts = [self._far_field(shooters, n_s, r_idx, s_loc, f, k_full, far[c], rng, corners)
                 for c in self._chunks(shooters, s_loc[far], _EXPAND_CHUNK)]
        if parts:
            f_pair, f_elem, f_val = (np.concatenate(x) for x in zip(*parts))
        else:
            f_pair = f_elem = np.zeros(0, np.int64)
            f_val = np.zeros((0, 4) if corners else 0)
        near_idx = np.flatnonzero(near)
        parts = []
        for c in self._chunks(shooters, s_loc[near_idx], _EXPAND_CHUNK // 8):
            sub = near_idx[c]
            p_, e_, v_ = self._near_field(shooters, n_s, r_idx[sub], s_loc[sub], rng)
            parts.append((np.arange(len(near_idx))[c][p_], e_, v_))
        if parts:
            n_pair, n_elem, n_val = (np.concatenate(x) for x in zip(*parts))
        else:
            n_pair = n_elem = np.zeros(0, np.int64)
            n_val = np.zeros((0, 4))
        n_recv = r_idx[near_idx][n_pair]
        n_shooter = s_loc[near_idx][n_pair]
        if corners:
            # The far entries' corner coefficients join the near ones, in shooter order.
            n_recv = np.concatenate([n_recv, r_idx[f_pair]])
            n_elem = np.concatenate([n_elem, f_elem])
            n_val = np.concatenate([n_val, f_val])
            n_shooter = np.concatenate([n_shooter, s_loc[f_pair]])
            order = np.argsort(n_shooter, kind="stable")
            n_recv, n_elem, n_val, n_shooter = (x[order] for x in
                                                (n_recv, n_elem, n_val, n_shooter))
            f_pair = f_elem = np.zeros(0, np.int64)
            f_val = np.zeros(0)
        # Pairs are sorted by shooter and the expansions keep their order: slice rows directly.
        f_shooter = s_loc[f_pair]
        f_recv = r_idx[f_pair]
        f_starts = np.searchsorted(f_shooter, np.arange(len(shooters) + 1))
        n_starts = np.searchsorted(n_shooter, np.arange(len(shooters) + 1))
        fresh = {}
        for j, p in enumerate(shooters):
            a, b = f_starts[j], f_starts[j + 1]
            c, d = n_starts[j], n_starts[j + 1]
            # (far receivers, far elements, far values, near receivers, near elements,
            #  near corner coefficients (n, 4))
            row = (f_recv[a:b].astype(np.int32), f_elem[a:b].astype(np.int32),
                   f_val[a:b].astype(np.float64), n_recv[c:d].astype(np.int32),
                   n_elem[c:d].astype(np.int32), n_val[c:d].astype(np.float64))
            fresh[int(p)] = row
        return fresh


def _emitter_light(h, emitter, entries=1 << 22):
    """(R,) each receiver's unoccluded direct light from the emitting patches (Σ F·L luminance,
    point-source form factors bounded by 1) — what an emitter's share is measured against; None
    with one emitting patch or none (every share is then whole); with more than
    ``ANALYTIC_EMITTERS`` (an emissive furnace: every patch glows) infinite, so no share counts
    (each is tiny, and the sum would cost receivers × emitters)."""
    em = np.flatnonzero(emitter)
    if len(em) < 2:
        return None
    if len(em) > ANALYTIC_EMITTERS:
        return np.full(h.n_receivers, np.inf)
    chunk = max(1, entries // len(em))
    poly = h.patch_polygon[em]
    c = np.where(h.patch_is_quad[em, None], poly.mean(axis=1), poly[:, :3].mean(axis=1))
    n_s, A = h.patch_normal[em], h.patch_area[em]
    lum = h.patch_emission[em] @ LUMINANCE
    cc, cn = np.einsum("kj,kj->k", c, c), np.einsum("kj,kj->k", c, n_s)
    x, n_r = h.receiver_point, h.receiver_normal
    out = np.empty(h.n_receivers)
    for a in range(0, h.n_receivers, chunk):
        xa, na = x[a:a + chunk], n_r[a:a + chunk]
        # d = c − x: d·d, d·n_r and −d·n_s as matrix products, (chunk, k) each.
        r2 = np.maximum(cc[None] + np.einsum("rj,rj->r", xa, xa)[:, None] - 2.0 * (xa @ c.T), 0.0)
        cr = np.maximum(na @ c.T - np.einsum("rj,rj->r", xa, na)[:, None], 0.0)
        cs = np.maximum(xa @ n_s.T - cn[None], 0.0)
        out[a:a + chunk] = (A * cr * cs / (np.pi * r2 * r2 + A * r2 + 1e-300)) @ lum
    return out


def _corner_weights(h):
    """(E, 4) weights of an element's corners in its mean (quads ¼, triangles ⅓, pad 0)."""
    return np.where(h.element_nverts[:, None] == 4, 0.25, np.array([[1 / 3, 1 / 3, 1 / 3, 0.0]]))


def _twin(h):
    """(R,) the receiver on the other side of each receiver."""
    R0 = h.n_receivers // 2
    return (np.arange(h.n_receivers) + R0) % h.n_receivers


def _entries(got, w, reachable, ev):
    """The rows ``got`` as (receiver (n,), element (n,), corner coefficients (n, 4)): receiver r
    gathers Σ coef · (the element's corner values) from each entry.

    Far entries spread their form factor over the element's corners by ``w``; near entries carry
    their own per-corner coefficients, re-weighted over the corners light can reach
    (``reachable`` (R,) bool, or None for all): a corner no light ever reached lies under an
    object (the floor under a block), and the visible part of the element next to it is lit like
    its reachable corners, not darkened by the enclosed one.
    """
    far_e = np.concatenate([g[1] for g in got]).astype(np.int64)
    far_c = np.concatenate([g[2] for g in got]).astype(np.float64)[:, None] * w[far_e]
    near_r, near_e, near_c = _near_entries(got, reachable, ev)
    far_r = np.concatenate([g[0] for g in got]).astype(np.int64)
    return (np.concatenate([far_r, near_r]), np.concatenate([far_e, near_e]),
            np.concatenate([far_c, near_c]))


def _near_entries(got, reachable, ev):
    """The near entries of rows ``got`` as (receiver, element, corner coefficients (n, 4)),
    re-weighted over the reachable corners (see :func:`_entries`)."""
    near_r = np.concatenate([g[3] for g in got]).astype(np.int64)
    near_e = np.concatenate([g[4] for g in got]).astype(np.int64)
    near_c = np.concatenate([g[5] for g in got]).astype(np.float64).reshape(-1, 4)
    if reachable is not None and len(near_e):
        g_live = near_c * reachable[ev[near_e]]
        s_all, s_live = near_c.sum(axis=1), g_live.sum(axis=1)
        near_c = np.where((s_live > 0)[:, None],
                          g_live * (s_all / np.where(s_live > 0, s_live, 1.0))[:, None], near_c)
    return near_r, near_e, near_c


#: Far entries above which :func:`_incident` splits them over two threads: below it the
#: threads' GIL hand-overs cost more than they save (the office's 16-patch steps, 0.2 M entries:
#: 3.1 ms on two threads, 2.5 ms on one; 0.8 M: 9.8 against 11.8 ms).
_INCIDENT_SPLIT = 1 << 19


def _incident(got, corner_values, w, reachable, ev, R, pool=None, elements=None):
    """(R, 3) Σ F·L over the rows ``got``: what each receiver gathers (radiance units, before
    reflection) from shooters whose element corners carry ``corner_values`` (E, 4, 3); the far
    entries of a large gather in two halves on ``pool``'s threads, given one. ``elements``: the
    shooters' elements, when known (only their means are then formed)."""
    # Far entries gather their element's w-weighted mean (3 values an entry, not 4 corners × 3);
    # near entries their own corner coefficients, as :func:`_entries` has them.
    near = [g for g in got if len(g[3])]
    # One band at a time: 1-D gathers are several times faster than rows of an (E, 3) array.
    if elements is None:
        elem_mean = np.einsum("ek,ekc->ce", w, corner_values)
    else:
        elem_mean = np.zeros((3, len(w)))
        elem_mean[:, elements] = np.einsum("ek,ekc->ce", w[elements], corner_values[elements])

    def far(part):
        r = np.concatenate([g[0] for g in part]).astype(np.intp)
        e = np.concatenate([g[1] for g in part]).astype(np.intp)
        f = np.concatenate([g[2] for g in part])
        # (float64 even without far entries: bincount of none gives integers)
        return np.stack([np.bincount(r, f * np.take(elem_mean[c], e), minlength=R)
                         for c in range(3)], axis=1).astype(np.float64, copy=False)

    if pool is not None and len(got) > 1 and sum(len(g[0]) for g in got) > _INCIDENT_SPLIT:
        a, b = pool.map(far, [got[0::2], got[1::2]])
        out = a + b
    else:
        out = far(got)
    if near:
        idx, elem, coef = _near_entries(near, reachable, ev)
        weights = np.einsum("nk,nkc->nc", coef, corner_values[elem])
        for c in range(3):
            out[:, c] += np.bincount(idx, weights[:, c], minlength=R)
    return out


def scatter(h, incident):
    """Exitant radiance (R, 3) from incident (R, 3) radiance-units light at every receiver."""
    return _scatter(h, incident, _twin(h))


def _scatter(h, incident, twin):
    """Exitant radiance from incident (R, 3): reflected on its side, transmitted to the other."""
    return h.receiver_rho * incident + (h.receiver_tau * incident)[twin]


def matrix_bytes(h):
    """Memory the full-matrix solvers need for ``h``: an (R, R) float64 gathering matrix."""
    return 8 * h.n_receivers ** 2


def choose_solver(h, settings):
    """The solver a bake of ``h`` runs: the setting's, or for ``"AUTO"`` Gauss-Seidel where the
    full matrix fits ``settings.matrix_budget_mb``, ray gathering otherwise. Why not progressive
    refinement (AUTO's choice up to 5 × 10⁸ patch × receiver pairs before): on every scene of
    ``bench.speed`` ray gathering at its default 16 samples is both faster and closer to Cycles —
    the Cornell box 0.89 % off in 0.6 s against 1.78 % in 4.8 s, the office 2.59 % in 1.8 s
    against 2.67 % in 17 s, the boxes 1.50 % in 0.7 s against 1.58 % in 4.9 s."""
    if settings.solver != "AUTO":
        return settings.solver
    if matrix_bytes(h) <= settings.matrix_budget_mb * 2 ** 20:
        return "GAUSS_SEIDEL"
    return "RAY_GATHER"


@dataclass(frozen=True)
class EnergyBalance:
    """Where the power injected into the solve went, in watts weighted by Rec. 709 luminance.

    ``emitted`` is what enters the solve: mesh emission plus the first reflection (and
    transmission) of Blender lights' irradiance (a lamp's light that hits nothing never enters).
    ``unshot`` is what was still unshot (or, for the gathering solvers, the residual) when the
    solve stopped; the ambient term shows it but it is neither absorbed nor escaped yet.
    ``escaped`` is what left the scene (each patch's shot power × the share of cosine-weighted
    rays from it that hit nothing); ``discretization`` is what the point receivers did not catch
    although it stayed in the scene (negative: what they over-caught) — a lamp's hot spot spread
    over coarse elements. ``error`` checks the solver's books; ``discretization`` judges the mesh.

    Attributes
    ----------
    emitted, absorbed, escaped, discretization, unshot : float — W (luminance)
    """

    emitted: float
    absorbed: float
    escaped: float
    discretization: float
    unshot: float

    @property
    def error(self) -> float:
        """|emitted − absorbed − escaped − discretization − unshot| / emitted (0 when nothing was
        emitted)."""
        if self.emitted <= 0:
            return 0.0
        return abs(self.emitted - self.absorbed - self.escaped - self.discretization
                   - self.unshot) / self.emitted


def escape_fractions(h, caster, offset, n=32, seed=0):
    """(P,) share of each patch's light that leaves the scene: cosine-weighted rays from
    stratified points on the patch that hit nothing (a window, a wall's outer side).

    Independent of the form factors: the solvers' own books count as "escaped" whatever their
    point receivers do not catch, which includes discretisation loss (a lamp's hot spot on coarse
    elements); this tells the two apart.
    """
    rng = np.random.default_rng(seed + 13)
    P = h.n_patches
    out = np.zeros(P)
    chunk = max(1, (1 << 18) // n)
    for a in range(0, P, chunk):
        b = min(P, a + chunk)
        k = b - a
        uv = _wrapped(stratified_unit_square(n, rng)[None] + rng.random((k, 1, 2)))
        pts = sample_polygons(h.patch_polygon[a:b], h.patch_is_quad[a:b], uv)
        d = _wrapped(stratified_unit_square(n, rng)[None] + rng.random((k, 1, 2)))
        normal = h.patch_normal[a:b]
        dirs = _cosine_directions(d, normal)
        org = pts + normal[:, None, :] * offset
        prim, _ = caster.intersect(org.reshape(-1, 3), dirs.reshape(-1, 3))
        out[a:b] = (prim.reshape(k, n) < 0).mean(axis=1)
    return out


class _Context:
    """What both solver families share: the hierarchy's weights, the initial light."""

    def __init__(self, h, direct_irradiance, rows, unit_direct=None, lights=None,
                 environment=None):
        self.h = h
        self.rows = rows
        self.R = h.n_receivers
        self.ev = h.element_vertices
        self.w = _corner_weights(h)
        self.valid = (self.w > 0)[:, :, None]
        self.twin = _twin(h)
        self.reflected = _scatter(h, direct_irradiance / np.pi, self.twin)
        self.L0 = h.receiver_emission + self.reflected
        # Receiver weights: Σ over the elements around a receiver of A_e · w — the area through
        # which a receiver's radiance leaves as power; Σ_r weight_r · F_r is the fraction of a
        # shot that lands on surfaces (the rest escapes).
        self.rw = rows.receiver_weight
        self.albedo = h.receiver_rho + h.receiver_tau
        #: (3,) the largest albedo per band: no mode of the iteration decays slower than it.
        self.max_albedo = self.albedo.max(axis=0) if len(self.albedo) else np.zeros(3)
        lit = direct_irradiance.max(axis=1) > 0
        lit = lit | lit[self.twin] & (h.receiver_tau.max(axis=1) > 0)[self.twin]
        self.lit = lit
        self.emitted = float((self.rw @ self.L0) @ LUMINANCE)
        self.translucent = bool(h.receiver_tau.any())
        self._reached = None                     # the reached set ambient() last measured
        #: (R,) or None: the Blender lights' irradiance per unit power (see solve_steps).
        self.unit_direct = unit_direct
        #: The Blender lights (their powers this solve's), None when there are none; the
        #: world's map.
        self.lights = lights if lights is not None and len(lights) else None
        self.environment = environment

    def scatter(self, incident):
        """:func:`_scatter`, without the transmitted term when nothing is translucent."""
        if self.translucent:
            return _scatter(self.h, incident, self.twin)
        return self.h.receiver_rho * incident

    def ambient(self, reached, unshot_power):
        """Cohen's ambient radiance (3,) for ``unshot_power`` (3,) spread over the surfaces light
        reached: ΣΔΦ / ΣA / (1 − ρ̄), ρ̄ the area-weighted albedo (reflected + transmitted)."""
        h = self.h
        if self._reached is None or not np.array_equal(reached, self._reached):
            # The reached set grows over a few steps and then stays: area and ρ̄ are kept.
            active = reached[self.ev].any(axis=1)
            area = h.element_area[active].sum()
            rho_bar = None
            if area > 0:
                albedo = self.albedo[self.ev[active, 0]]
                rho_bar = (h.element_area[active, None] * albedo).sum(0) / area
            self._reached, self._area, self._rho_bar = reached.copy(), area, rho_bar
        area, rho_bar = self._area, self._rho_bar
        if area <= 0:
            return np.zeros(3), 0.0, np.zeros(3)
        return unshot_power / area / np.maximum(1 - rho_bar, 1e-3), area, rho_bar

    def finish(self, L, reached, unshot_power, unshot_signed, unshot_abs, absorbed, escaped,
               settings, shot=None, **kw):
        """Add the ambient term, estimate the error, balance the energy → Solution.

        unshot_power (3,): the unshot power the ambient term spreads (of surfaces light reaches);
        unshot_signed (3,): all of it; unshot_abs (3,): all of it, unsigned corner by corner.
        """
        h = self.h
        ambient = np.zeros(3)
        error = 0.0
        if self.emitted > 0:
            amb, area, rho_bar = self.ambient(reached, unshot_power)
            amb_abs, _, _ = self.ambient(reached, unshot_abs)
            if settings.ambient:
                ambient = amb
                L = L + np.where(reached[:, None], self.albedo * ambient[None, :], 0.0)
            # Error estimate: the part of the answer the solve did not compute (what the ambient
            # term stands in for, unsigned), relative to the mean exitant radiance of the
            # surfaces light reached — a bound, not the error itself: the ambient term usually
            # gets most of it right.
            mean_l = float((self.rw[reached] @ L[reached]) @ LUMINANCE) / max(
                float(self.rw[reached].sum()), 1e-300)
            if mean_l > 0:
                error = float((rho_bar * amb_abs) @ LUMINANCE) / mean_l
        if settings.strict:
            assert np.isfinite(L).all() and (L >= -1e-9 * max(L.max(), 1.0)).all()
        L = np.maximum(L, 0.0)       # overshooting can leave a hair below zero in the dark
        kept = self.emitted - escaped
        # What really left the scene: each patch's shot power × its escaping share (rays); the
        # rest of the books' "escaped" is discretisation loss.
        out = 0.0
        probes = 0
        if shot is not None and self.emitted > 0:
            esc = self.rows.saved.get("escape")
            if esc is None:              # colour-free: a relight reuses it
                probes = _ESCAPE_RAYS * h.n_patches
                esc = self.rows.saved["escape"] = escape_fractions(
                    h, self.rows.caster, self.rows.offset, _ESCAPE_RAYS, seed=settings.seed)
            out = float(shot @ esc)
        energy = EnergyBalance(emitted=np.pi * self.emitted, absorbed=np.pi * absorbed,
                               escaped=np.pi * out, discretization=np.pi * (escaped - out),
                               unshot=np.pi * float(unshot_signed @ LUMINANCE))
        rows = self.rows
        return Solution(receiver_radiance=L,
                        unshot_fraction=float(unshot_abs @ LUMINANCE) / kept if kept > 0 else 0.0,
                        escaped_fraction=out / self.emitted if self.emitted > 0 else 0.0,
                        ambient=ambient, rows_computed=rows.computed,
                        seconds_form_factors=rows.seconds, gathered=reached,
                        rays_skipped=rows.rays_skipped, error_estimate=error, energy=energy,
                        escape_rays=probes, **kw)


def solve(h, direct_irradiance, caster, settings, progress=None, should_cancel=None,
          tol=TOLERANCES):
    """Solve for the radiance at every receiver with the solver :func:`choose_solver` picks.

    ``"PROGRESSIVE"``: shoot until the unshot power falls below ``settings.unshot_threshold`` of
    the power that stays in the scene (Cohen et al. 1988), overshooting (``settings.overshoot``).
    ``"GAUSS_SEIDEL"`` / ``"JACOBI"``: gather with the full (R, R) matrix until the residual — the
    unshot power of the equivalent shooting — falls below the same threshold.

    Parameters
    ----------
    h : Hierarchy
    direct_irradiance : (R, 3) float64 — irradiance from Blender lights at each receiver
    caster : RayCaster
    settings : BakeSettings
    progress : callable(fraction, message) or None
    should_cancel : callable() -> bool or None; when it returns True, :class:`BakeCancelled`
    tol : Tolerances

    Returns
    -------
    Solution
    """
    return drive(solve_steps(h, direct_irradiance, caster, settings, tol), progress, should_cancel)


def form_factor_rows(h, caster, settings, tol=TOLERANCES):
    """The colour-free form-factor store a solve of ``h`` fills: rows cached within
    ``settings.form_factor_cache_mb``, the full-matrix solvers' matrix, the ray-gather table.
    Keep it (and ``caster``) to re-solve the same geometry with other colours — a relight — and
    :meth:`close` it when done."""
    return _Rows(h, caster, settings, tol, np.random.default_rng(settings.seed))


def solve_steps(h, direct_irradiance, caster, settings, tol=TOLERANCES, rows=None,
                unit_direct=None, lights=None, environment=None):
    """:func:`solve` in steps (see :mod:`radiosity_baker.core.steps`): one shooting step or
    sweep per ``next()``, each yielding its unshot fraction and a preview of the (R, 3) receiver
    radiance so far (with the ambient term); returns the :class:`Solution`.

    ``rows``: a :func:`form_factor_rows` of the same geometry from an earlier solve (its
    ``h`` may have other colours): what it holds is not computed again. Without it the solve
    makes its own and closes it. ``unit_direct`` (R,): the Blender lights' irradiance per unit
    power, summed over them — colour-free, it picks what ray gathering shoots analytically, so
    that a relight (other colours, other strengths) picks what the bake did. ``lights``: the
    scene's Blender lights and the world's map ``environment``, for ray gathering's direct light
    on contact lines."""
    own = rows is None
    if own:
        rows = form_factor_rows(h, caster, settings, tol)
    rows.reset_counts()
    ctx = _Context(h, direct_irradiance, rows, unit_direct, lights, environment)
    method = choose_solver(h, settings)
    try:
        if method == "PROGRESSIVE":
            return (yield from _progressive(ctx, settings, tol))
        if method == "RAY_GATHER":
            return (yield from _ray_gathering(ctx, settings))
        return (yield from _gathering(ctx, settings, method == "JACOBI"))
    finally:
        if own:
            rows.close()


def _eta(t_start, frac):
    """' · about N s left' from the elapsed time and the fraction done, or '' early on."""
    elapsed = time.perf_counter() - t_start
    if frac < 0.02 or elapsed < 0.5:
        return ""
    return f" · about {elapsed * (1 - frac) / frac:.0f} s left"


def _progress_fraction(left, kept, target):
    """Fraction done on a log scale: unshot from 1 down to ``target`` of what stays."""
    if kept <= 0:
        return 1.0
    return min(1.0, max(0.0, np.log(max(left, 1e-300) / kept) / np.log(target)))


def _step_cap(h):
    """Most patches one step may shoot so that their rows — one entry per receiver and shooter
    element, about receivers/2 × elements per patch each — stay within _STEP_ENTRIES."""
    per_row = 0.5 * h.n_receivers * h.n_elements / max(h.n_patches, 1)
    return max(1, int(_STEP_ENTRIES // max(per_row, 1.0)))


def _receiving(h, gathered):
    """(P,) bool: patches with an element corner that light reached."""
    return np.bincount(h.element_patch, gathered[h.element_vertices].any(axis=1),
                       minlength=h.n_patches) > 0


def _progressive(ctx, settings, tol):
    """Progressive refinement shooting with overshooting.

    Unshot radiance is signed: with ``settings.overshoot`` a shooting patch also shoots the light
    it is expected to receive later — its albedo times the ambient radiance of everything still
    unshot (Feda & Purgathofer 1992) — and keeps the negative of that as its unshot radiance; the
    light it then receives cancels it instead of being shot again. Patches are chosen by the size
    of their unshot power, either sign.
    """
    h, rows, R, ev, w = ctx.h, ctx.rows, ctx.R, ctx.ev, ctx.w
    valid = ctx.valid
    L = ctx.L0.copy()
    # Unshot radiance per element corner (E, 4, 3); an element's unshot is the w-weighted mean.
    corner_unshot = h.patch_emission[h.element_patch][:, None, :] + ctx.reflected[ev]
    corner_unshot *= valid
    patch_order, patch_start = rows.patch_order, rows.patch_start
    # Equal ranks shoot in this fixed order (:func:`_largest`): the faces shuffled, each face's
    # front before its back (a two-sided lamp's sides shoot the same power).
    shuffled = 2 * np.random.default_rng(0).permutation(h.n_patches // 2)
    ties = np.concatenate([shuffled, shuffled + 1])
    patch_albedo = np.zeros((h.n_patches, 3))
    patch_albedo[h.element_patch] = ctx.albedo[ev[:, 0]]

    def patch_power():
        a = h.element_area[:, None] * np.einsum("ek,ekc->ec", w, corner_unshot)
        return np.stack([np.bincount(h.element_patch, a[:, c], minlength=h.n_patches)
                         for c in range(3)], axis=1)

    def patch_size(extra=None):
        # Unsigned, corner by corner: overshooting leaves corners of one patch above and below
        # zero, which a signed sum would cancel. With ``extra`` (P, 3): of unshot + overshoot.
        c = (corner_unshot if extra is None else
             corner_unshot + np.take(extra, h.element_patch, axis=0)[:, None, :])
        # (A 2-D product: numpy's stacked (E, 4, 3) @ (3,) is several times slower.)
        lum = (np.abs(c).reshape(-1, 3) @ LUMINANCE).reshape(-1, 4)
        a = h.element_area * np.einsum("ek,ek->e", w, lum)
        return np.bincount(h.element_patch, a, minlength=h.n_patches)

    power = patch_power()
    total0 = ctx.emitted
    escaped = absorbed = 0.0
    shot_total = np.zeros(h.n_patches)                # luminance power each patch has shot
    gathered = ctx.lit.copy()                         # receivers that light reaches
    reachable = gathered | (h.receiver_emission.max(axis=1) > 0)
    shots = steps = 0
    step_cap = _step_cap(h)
    size = patch_size()                               # unsigned unshot power per patch
    receives = _receiving(h, gathered)                # patches light reached, kept up to date
    absorptance = 1 - ctx.albedo
    # Corner → receiver with the pad corners sent to an appended zero row: one gather adds a
    # step's light to every valid corner (a masked add is several times slower).
    ev_pad = np.where(valid[:, :, 0], ev, R)
    inc_pad = np.zeros((R + 1, 3))

    def preview():
        # What the display shows between steps (Cohen et al. 1988): the light shot so far plus
        # the ambient term for what is still unshot.
        if not settings.ambient:
            return np.maximum(L, 0.0)
        amb, _, _ = ctx.ambient(gathered, power[receives].sum(axis=0))
        amb = np.maximum(amb, 0.0)
        return np.maximum(L + np.where(gathered[:, None], ctx.albedo * amb[None, :], 0.0), 0.0)

    t_start = time.perf_counter()
    frac, message = 0.0, "shooting"
    while total0 > 0:
        left = float(size.sum())
        if left <= settings.unshot_threshold * (total0 - escaped):
            break
        if shots >= settings.max_shots or time.perf_counter() - t_start > settings.max_seconds:
            break
        extra_all = np.zeros((h.n_patches, 3))
        if settings.overshoot:
            # Only patches that receive light expect more of it (not a wall's outer side).
            amb, _, _ = ctx.ambient(gathered, power[receives].sum(axis=0))
            extra_all = patch_albedo * np.maximum(amb, 0.0)[None, :] * receives[:, None]
        # Patches are ranked by what they would shoot now: unshot plus the overshoot.
        rank = patch_size(extra_all) if settings.overshoot else size
        k = min(settings.shots_per_step, step_cap, int((rank > 0).sum()))
        if k == 0:
            break
        chosen = _largest(rank, k, ties)
        chosen = chosen[rank[chosen] > 0]
        extra = extra_all[chosen]
        # The chosen patches' elements (disjoint), and each one's overshoot (n, 1, 3).
        elems = np.concatenate([patch_order[patch_start[p]:patch_start[p + 1]] for p in chosen])
        extra_e = np.repeat(extra, patch_start[chosen + 1] - patch_start[chosen], axis=0)
        extra_e = extra_e[:, None, :] * valid[elems]
        corner_unshot[elems] += extra_e
        wanted = [int(p) for p in chosen]
        if all(p in rows.cache for p in wanted):     # a relight: nothing to wait for
            got = rows.get(wanted)
            incident = _incident(got, corner_unshot, w, reachable, ev, R, rows.pool, elems)
        else:
            got = yield from in_background(rows.get, wanted, fraction=frac, message=message)
            incident = yield from in_background(_incident, got, corner_unshot, w, reachable, ev,
                                                R, rows.pool, elems, fraction=frac,
                                                message=message)
        shot_each = (power[chosen] + h.patch_area[chosen, None] * extra) @ LUMINANCE
        shot_total[chosen] += shot_each
        shot = float(shot_each.sum())
        corner_unshot[elems] = -extra_e
        # What did not land on a surface left the scene (a window, a wall's outer side).
        landed = ctx.rw @ incident
        escaped += shot - float(landed @ LUMINANCE)
        absorbed += float((ctx.rw @ (incident * absorptance)) @ LUMINANCE)
        if settings.strict and settings.form_factor_method != "HEMICUBE":
            # A point's form factors to everything it sees sum to at most its hemisphere (1).
            # (The hemicube's receiver values come from reciprocity with the shooter's hemicube,
            # which only bounds the shooter's row: its delta form factors sum to 1.)
            worst = int(np.argmax(rows.f_sum))
            assert rows.f_sum[worst] <= 1 + tol.row_sum_slack, (
                f"form factors of receiver {worst} sum to {rows.f_sum[worst]:.6f} > 1")
        inc = ctx.scatter(incident)
        L += inc
        got_light = (inc[:, 0] > 0) | (inc[:, 1] > 0) | (inc[:, 2] > 0)
        if not gathered.all(where=got_light):
            gathered |= got_light
            reachable |= gathered
            receives = _receiving(h, gathered)
        inc_pad[:R] = inc
        corner_unshot += np.take(inc_pad, ev_pad, axis=0)
        power = patch_power()
        size = patch_size()
        if settings.strict:
            assert np.isfinite(inc).all(), "non-finite gather"
            if not settings.overshoot:
                assert (inc >= 0).all(), "negative gather without overshooting"
                landed_lum = float(landed @ LUMINANCE)
                assert landed_lum <= shot * (1 + tol.landed_slack), (
                    f"a step landed {landed_lum / shot:.4f} × the power it shot")
                if ctx.albedo.max() * (1 + tol.landed_slack) < 1:
                    assert float(size.sum()) <= left * (1 + tol.invariant_slack), \
                        "unshot power rose"
        shots += len(chosen)
        steps += 1
        now = float(size.sum())
        kept = max(total0 - escaped, 1e-300)
        frac = _progress_fraction(now, kept, settings.unshot_threshold)
        message = f"shot {shots} patches, unshot {min(now / kept, 1.0):.2%}" + _eta(t_start, frac)
        yield Step(frac, message, unshot_fraction=now / kept, preview=preview)
    unshot_abs = np.einsum("e,ek,ekc->c", h.element_area, w, np.abs(corner_unshot))
    return ctx.finish(L, gathered, power[receives].sum(axis=0), power.sum(axis=0), unshot_abs,
                      absorbed, escaped, settings, shot=shot_total, solver="PROGRESSIVE", shots=shots,
                      steps=steps)


def _largest(values, k, ties):
    """The ``k`` largest of ``values`` (n,), largest first; equal values (to 12 digits) in the
    order of ``ties`` (n,), a fixed order of the indices. A symmetric scene (a furnace) ranks
    many patches the same up to rounding, and the last bits of a sum differ between CPUs
    (numpy's AVX-512 kernels add in another order): which of them shoots first must not depend
    on the machine (the same bake everywhere). Shuffled, not in index order: index order shoots
    one wall's patches after another, and a furnace stopped early shows it (one wall at 2.4 for
    2.0). With overshooting, in most orders a ρ = 0.999 furnace overshoots its answer by 5–18 %
    and crawls back at 0.1 % a bounce (see tests/test_solvers.py)."""
    q = np.round(values / values.max(), 12)          # (the caller's k ≥ 1: a value > 0)
    kth = np.partition(q, len(q) - k)[len(q) - k]
    cand = np.flatnonzero(q >= kth)
    return cand[np.lexsort((ties[cand], -q[cand]))][:k]


def _gathering(ctx, settings, jacobi):
    """Full-matrix gathering: Gauss-Seidel (or Jacobi) sweeps of L = L₀ + S(K L).

    K (R, R) maps exitant radiance at the receivers (the shooters' element corners) to incident
    radiance at every receiver; S reflects and transmits (per band: the bands share K). Built once
    from every patch's form-factor row — the same rows the progressive solver shoots with.
    Gauss-Seidel updates blocks of receivers (both sides together, for transmission) in place.
    """
    h, rows, R, ev, w = ctx.h, ctx.rows, ctx.R, ctx.ev, ctx.w
    t_start = time.perf_counter()
    patches = np.arange(h.n_patches)
    batch = max(1, min(settings.shots_per_step * 4, 4 * _step_cap(h)))

    def add(flat, idx, elem, coef):
        for k in range(4):
            m = coef[:, k] != 0
            np.add.at(flat, idx[m] * R + ev[elem[m], k], coef[m, k])

    if "matrix" in rows.saved:
        # A relight: the matrix is colour-free; only the near entries' re-weighting by where
        # light reaches depends on the light.
        K0, near_rows = rows.saved["matrix"]
        K = K0.copy()
    else:
        K = np.zeros((R, R))
        near_rows = []
        for a in range(0, len(patches), batch):
            got = yield from in_background(rows.full_rows, patches[a:a + batch],
                                           fraction=0.5 * a / len(patches), message="form factors")
            add(K.reshape(-1), *_entries(got, w, None, ev))
            near = [g for g in got if len(g[3])]
            if near:
                e = np.zeros(0, np.int32)
                f = np.zeros(0, np.float64)
                near_rows += [(e, e, f, g[3], g[4], g[5]) for g in near]
            frac = 0.5 * min(1.0, (a + batch) / len(patches))
            # Until the sweeps start, the display shows the emitters and the direct light.
            yield Step(frac, f"form factors: {min(a + batch, len(patches))} of {len(patches)} "
                       "patches" + _eta(t_start, frac), preview=lambda: np.maximum(ctx.L0, 0.0))
        rows.saved["matrix"] = (K.copy(), near_rows)
    flat = K.reshape(-1)
    # Which receivers light reaches (the fixed point of "gathers from a reached corner"), then
    # near entries re-weighted over reached corners as the shooting solver does.
    reached = ctx.lit | (h.receiver_emission.max(axis=1) > 0)
    for _ in range(64):
        got_light = K @ reached.astype(np.float64)
        grow = _scatter(h, np.repeat(got_light[:, None], 3, axis=1), ctx.twin).max(axis=1) > 0
        new = reached | grow
        if (new == reached).all():
            break
        reached = new
    # Receivers that gather light (the ambient term's surfaces; not a wall's outer side).
    got_light = K @ reached.astype(np.float64)
    gathers = ctx.lit | (_scatter(h, np.repeat(got_light[:, None], 3, axis=1), ctx.twin)
                         .max(axis=1) > 0)
    if near_rows:
        idx, elem, raw = _entries(near_rows, w, None, ev)
        _, _, live = _entries(near_rows, w, reached, ev)
        add(flat, idx, elem, live - raw)

    L0 = ctx.L0
    L = L0.copy()
    R0 = R // 2
    block = 256
    rho, tau = h.receiver_rho, h.receiver_tau
    max_sweeps = max(1, settings.max_shots // max(h.n_patches, 1))
    sweeps = 0
    t_solve = time.perf_counter()

    def residual(L):
        KL = K @ L
        return KL, L0 + _scatter(h, KL, ctx.twin) - L

    # Sweeps cost no rays, so they go as far as ray gathering's (_SWEEP_GOAL): stopped at the
    # threshold itself, the ambient term spread the last 0.8 % over every surface by its albedo,
    # and a luminaire housing's dim outer sides read 2.4 % over Cycles (0.2 % at a tenth).
    goal = settings.unshot_threshold * _SWEEP_GOAL
    KL, res = residual(L)
    while True:
        unshot_abs = ctx.rw @ np.abs(res)
        landed = ctx.rw @ KL
        escaped = float((ctx.rw @ L - landed) @ LUMINANCE)
        kept = ctx.emitted - escaped
        left = float(unshot_abs @ LUMINANCE)
        if ctx.emitted <= 0 or left <= goal * kept:
            break
        if sweeps >= max_sweeps or time.perf_counter() - t_start > settings.max_seconds:
            break
        if jacobi:
            L = L + res
        else:
            for a in range(0, R0, block):
                b = min(a + block, R0)
                inc0 = K[a:b] @ L
                inc1 = K[R0 + a:R0 + b] @ L
                L[a:b] = L0[a:b] + rho[a:b] * inc0 + tau[R0 + a:R0 + b] * inc1
                L[R0 + a:R0 + b] = L0[R0 + a:R0 + b] + rho[R0 + a:R0 + b] * inc1 + tau[a:b] * inc0
        sweeps += 1
        KL, res = residual(L)
        if settings.overshoot:
            # The ambient estimate as a coarse correction: what the residual would still add,
            # spread evenly over the surfaces light reaches (exact in a furnace; removes the
            # slowly converging smooth part in bright rooms).
            amb, _, _ = ctx.ambient(gathers, ctx.rw[gathers] @ res[gathers])
            corr = np.where(gathers[:, None], ctx.albedo * np.maximum(amb, 0.0)[None, :], 0.0)
            KL_c, res_c = residual(L + corr)
            if (ctx.rw @ np.abs(res_c)) @ LUMINANCE < (ctx.rw @ np.abs(res)) @ LUMINANCE:
                L, KL, res = L + corr, KL_c, res_c
        frac = 0.5 + 0.5 * _progress_fraction(left, max(kept, 1e-300), goal)
        yield Step(frac, f"sweep {sweeps}, unshot {min(left / max(kept, 1e-300), 1.0):.2%}"
                   + _eta(t_solve, (frac - 0.5) * 2), unshot_fraction=left / max(kept, 1e-300),
                   preview=lambda: np.maximum(L + res, 0.0))
    absorbed = float((ctx.rw @ (KL * (1 - ctx.albedo))) @ LUMINANCE)
    # The residual is the light the next Jacobi step adds: in the shown result it is the unshot
    # light the shooting solver would show (received, not yet passed on), which the ambient term
    # then carries on. The energy balance is that of L before it (the residual counts as unshot).
    lum_e = h.element_area * np.einsum("ek,ek->e", w, (L @ LUMINANCE)[ev])
    shot = np.bincount(h.element_patch, lum_e, minlength=h.n_patches)
    L = L + res
    return ctx.finish(L, gathers, ctx.rw[gathers] @ res[gathers], ctx.rw @ res, unshot_abs,
                      absorbed, escaped, settings, shot=shot,
                      solver="JACOBI" if jacobi else "GAUSS_SEIDEL", shots=0, steps=sweeps)


#: RAY_GATHER shoots at most this many emitting patches with analytic rows; with more, every
#: emitter's light is gathered through the ray table (exact in a furnace, noisier for a lamp).
ANALYTIC_EMITTERS = 1024
#: Cosine-weighted rays per receiver for RAY_GATHER's table, per visibility sample.
_GATHER_RAYS_PER_SAMPLE = 16
#: Rays per receiver cluster that tell enclosed receivers (no ray reaches a front) from open ones.
_OPENNESS_RAYS = 16
#: Contact lines (a block standing on the floor): a receiver whose gather rays meet another
#: surface within this share of the diagonal of where they start, in one of its elements, …
_CONTACT_REACH = 1e-3
#: … (farther than this share of the element's size from its edges, or near a corner that is
#: not inset: see :meth:`_Rows._contact_count`) …
_CONTACT_EDGE = 0.05
#: … for more than this share of its rays, is corrected by :func:`_contact_correction`:
_CONTACT_SHARE = 0.05
#: with this many rays; those that hit within this share of the diagonal …
_CONTACT_RAYS = 32
_CONTACT_NEAR = 0.05
#: … take the emitters' direct light at the point they hit (this many shadow rays to each
#: emitting patch), not their element's corners' interpolation …
_CONTACT_LIGHT_SAMPLES = 8
#: … when no more patches than this emit (else the contact lines keep the table's answer).
_CONTACT_EMITTERS = 32
#: At most about this many rays for the contact lines (past it, the receivers most in contact).
_CONTACT_MAX_RAYS = 1 << 23
#: Inside an element the emitters' direct light is not the interpolation of its corners' — under
#: a lamp a hot spot bulges above it, the top of a wall below a ceiling light sags under it —
#: and the gather rays that land there would take the interpolation (on the Cornell box the
#: room comes out 0.5 % too dark, the ceiling's middle 0.6 %). Ray gathering adds each lit
#: element's bubble (1 at its centre, 0 at its corners: :func:`bubble_weights`) × the difference
#: between the direct light at its centre (this many shadow rays to each emitting patch) and
#: the corners' interpolation there …
_BUBBLE_LIGHT_SAMPLES = 8
#: … up to about this many shadow rays (past it, no bubbles), for the elements whose bubble is
#: at least this share of their light (each costs a table entry for every receiver whose rays
#: land on it: on the floor plan, whose elements are small, most bubbles are smaller than this —
#: the table without the cut took 0.2–0.3 GB more; on the Cornell box the cut costs 0.005 % of
#: error at 64 samples).
_BUBBLE_MAX_RAYS = 1 << 23
_BUBBLE_MIN = 0.005
#: The Blender lights' bubbles (:func:`_light_bubbles_that_count`) where the light is smooth
#: inside the element: every corner lit, and the centre within this share of its corners'
#: interpolation — past it the element holds a shadow's edge, not a bulge (the office at 64
#: samples against Cycles, bubbles refined in penumbras as first tried: 0.879 % without the
#: cut, 0.858 % with it).
_LIGHT_BUBBLE_MAX = 0.25


def _table_incident(table, Le, R, pool=None):
    """(R, 3) Σ val · Le[col] over a ray table — CSR parts (row, start, col, val) of disjoint
    rows — for radiance Le at its columns: a gather and a segmented sum per part and band (1-D
    gathers are several times faster than rows of an (n, 3) array); the parts split over
    ``pool``'s threads (numpy releases the GIL)."""
    out = np.zeros((R, 3))
    bands = np.ascontiguousarray(Le.T, dtype=np.float32)

    def part(p):
        row, start, col, val = p
        if len(row):
            for c in range(3):
                out[row, c] += np.add.reduceat(np.take(bands[c], col) * val, start)

    if pool is not None and len(table) > 1:
        list(pool.map(part, table))
    else:
        for p in table:
            part(p)
    return out


#: The gathered light of a receiver cluster is averaged with its neighbours' (clusters sharing an
#: element with it) within this share of its rays' harmonic mean distance (Ward's irradiance
#: caching radius: small where something stands close, at a block's base or in a corner) …
_SMOOTH_RADIUS = 0.3
#: … at this many gather rays, shrinking as 1 / rays (the noise it averages away shrinks, the
#: blur of the light's own detail does not): at the default 256 rays it reaches few neighbours.
_SMOOTH_RAYS = 64


def _smoothing(h, rep, cluster, ev, w, inv_distance, live, n_rays):
    """Neighbour weights for :func:`_smoothed`, from the geometry only (a relight keeps them).

    rep, cluster : receiver clusters (:func:`receiver_clusters`); ``ev``, ``w`` (E, 4) the
    elements' receivers and corner weights; ``inv_distance`` (C,) each cluster's mean 1/t over
    its gather rays (0: it gathers nothing); ``live`` (C,) bool open (not enclosed).

    Cluster j counts for cluster i with weight max(0, 1 − |p_i − p_j| / r), r = radius × the
    smaller of their harmonic mean distances, where both share an element, face the same way
    and are both open or both enclosed; itself with weight 1.

    Returns (i, j, weight, C) as flat arrays, or None where no neighbour counts.
    """
    C = len(rep)
    share = _SMOOTH_RADIUS * _SMOOTH_RAYS / max(n_rays, 1)
    mean_distance = np.where(inv_distance > 0, 1.0 / np.maximum(inv_distance, 1e-300), 0.0)
    ce = np.where(w > 0, cluster[ev], -1)                              # (E, 4)
    # Only elements whose radius can reach from one corner to another (none, at the default rays
    # in a large floor plan: there it costs a scan of the elements).
    corners = h.receiver_position[ev]
    edge = np.full(len(ev), np.inf)
    for a, b in ((0, 1), (1, 2), (2, 3), (3, 0), (0, 2), (1, 3)):
        d = np.linalg.norm(corners[:, a] - corners[:, b], axis=1)
        edge = np.minimum(edge, np.where((w[:, a] > 0) & (w[:, b] > 0), d, np.inf))
    reach = share * np.where(ce >= 0, mean_distance[np.maximum(ce, 0)], 0.0).max(axis=1)
    ce = ce[reach >= edge]
    i = np.repeat(ce, 4, axis=1).ravel()
    j = np.tile(ce, (1, 4)).ravel()
    ok = (i >= 0) & (j >= 0) & (i != j)
    key = np.unique(i[ok] * C + j[ok])
    i, j = key // C, key % C
    r = share * np.minimum(mean_distance[i], mean_distance[j])
    d = np.linalg.norm(h.receiver_position[rep[i]] - h.receiver_position[rep[j]], axis=1)
    wt = np.clip(1.0 - d / np.maximum(r, 1e-300), 0.0, 1.0)
    wt *= (live[i] == live[j]) & \
        (np.einsum("ij,ij->i", h.receiver_normal[rep[i]], h.receiver_normal[rep[j]]) > 0.99)
    keep = np.flatnonzero(wt > 0)
    if not len(keep):
        return None
    return i[keep], j[keep], wt[keep], C


def _smoothed(smoothing, x):
    """(C, 3) ``x`` (C, 3) per cluster averaged over the neighbours :func:`_smoothing` gives."""
    i, j, wt, C = smoothing
    total = 1.0 + np.bincount(i, wt, minlength=C)
    return (x + np.stack([np.bincount(i, wt * x[j, c], minlength=C) for c in range(3)], axis=1)) \
        / total[:, None]


def _faces_scene(h, receivers, eps):
    """(n,) bool: part of the scene's bounding box lies in front of each receiver's plane
    (farther than ``eps``) — something might be seen from there."""
    lo, hi = h.receiver_position.min(axis=0), h.receiver_position.max(axis=0)
    n = h.receiver_normal[receivers]
    far = np.maximum(n * lo, n * hi).sum(axis=1)      # the box corner farthest along n
    return far - np.einsum("ij,ij->i", n, h.receiver_position[receivers]) > eps


#: Rounds of :func:`receiver_clusters`' split of receivers that do not see each other.
_CLUSTER_ROUNDS = 3


def receiver_clusters(h, caster=None, offset=0.0):
    """Receivers that share a position (within 10⁻⁶ of the scene) and a normal — and, with
    ``caster``, see each other: the corners of the faces on either side of a contact line (a
    shelf standing on the floor, on the floor's vertices) are two clusters, one lit, one under
    the shelf (each receiver sits a hair inside its own face; the segment between two of them,
    ``offset`` off the surface, meets the shelf's side).

    Returns
    -------
    rep : (C,) int64 — one receiver of each cluster
    cluster : (R,) int64 — the cluster of each receiver
    """
    q = np.round(h.receiver_position / (1e-6 * h.diagonal)).astype(np.int64)
    qn = np.round(h.receiver_normal * 1e4).astype(np.int64)
    key = np.concatenate([q, qn], axis=1)
    order = np.lexsort(key.T[::-1])
    k = key[order]
    start = np.concatenate([[True], (k[1:] != k[:-1]).any(axis=1)])
    cid = np.cumsum(start) - 1
    cluster = np.empty(len(key), np.int64)
    cluster[order] = cid
    rep = order[start]
    if caster is None:
        return rep, cluster
    lift = h.receiver_normal * offset
    C = len(rep)
    for _ in range(_CLUSTER_ROUNDS):
        # Members that do not see their cluster's representative leave it, together: those of
        # one old cluster form a new one (a vertex in a shelf's corner: one more round).
        todo = np.flatnonzero(rep[cluster] != np.arange(len(cluster)))
        org = h.receiver_point[rep[cluster[todo]]] + lift[todo]
        apart = todo[~caster.visible(org, h.receiver_point[todo] + lift[todo])]
        if not len(apart):
            break
        old, first = np.unique(cluster[apart], return_index=True)
        fresh = np.full(C, -1)
        fresh[old] = C + np.arange(len(old))
        cluster[apart] = fresh[cluster[apart]]
        rep = np.concatenate([rep, apart[first]])
        C = len(rep)
    return rep, cluster


#: Ray gathering sweeps until the unshot power is under this share of ``unshot_threshold``: a
#: sweep costs the table's entries, not rays (the office: 5 → 8 sweeps, the same time), and
#: the extrapolation from a residual that has not settled puts the rest of the series where
#: the last bounce was, not where the next ones go (the office at 64 samples, far from its
#: lamp: −1.0 % against Cycles at the default 1 %, −0.4 % at a tenth).
_SWEEP_GOAL = 0.1


@lru_cache(maxsize=None)
def _malloc_trim():
    """glibc's ``malloc_trim``, or None elsewhere."""
    try:
        import ctypes
        trim = ctypes.CDLL("libc.so.6").malloc_trim
    except (OSError, AttributeError):
        return None
    trim.argtypes = [ctypes.c_size_t]
    return trim


def _trim_heap():
    """Hand the C heap's free memory back to the system (glibc's ``malloc_trim``; nothing
    elsewhere). Each sweep runs on a fresh worker thread (:func:`steps.in_background`), whose
    allocator arena keeps what the sweep freed: the floor plan's peak grew ~20 MB a sweep."""
    trim = _malloc_trim()
    if trim is not None:
        trim(0)


def _placed_lights(lights):
    """The point, spot and area lights of ``lights`` (not the world, not portals), or None."""
    if lights is None:
        return None
    keep = np.flatnonzero(np.isin(lights.kind, (POINT, SPOT, AREA)) & ~(lights.portal > 0))
    return lights.subset(keep) if len(keep) else None


def _lights_subset(lights, names):
    """The ``lights`` named ``names`` (in that order), or None if one is missing."""
    where = {n: i for i, n in enumerate(lights.names)}
    if any(n not in where for n in names):
        return None
    return lights.subset([where[n] for n in names])


def _bright_bubble(h, elements, bubble, lights):
    """(k, 3) what the bright ``elements`` send beyond their corners' interpolation, from the
    Blender lights' direct light in them (at ``lights``' powers now, a relight's): their albedo
    × (the light at the centre less its corners' interpolation there) / π × the ratio of that
    excess's mean over the element to its value at the centre for light that varies
    quadratically inside it — 2/3 on a quad (bilinear corners: the excess is a(1 − s²) +
    b(1 − t²) on [−1, 1]², whatever the direction), 3/4 on a triangle (linear corners: the mean
    is P/12 and the centre's P/9, P the sum of its squared edges); None without ``bubble``
    (:meth:`_Rows.bright_light_bubbles`' names, centre and corners)."""
    if bubble is None or lights is None:
        return None
    names, centre, corners = bubble
    sub = _lights_subset(lights, names)
    if sub is None:
        return None
    mean = np.where(h.element_nverts[elements] == 4, 2.0 / 3.0, 3.0 / 4.0)
    return mean[:, None] * _light_excess(h, elements, centre, corners, sub)[elements]


def _light_excess(h, elements, centre, corners, lights):
    """(E, 3) the albedo × direct radiance of ``lights`` at the centres of ``elements`` (k,) less
    the interpolation of their corners' there, from their irradiance per unit power at the
    centres (k, l) and ``corners`` (k, 4, l), at the lights' powers now (see :func:`_excess`)."""
    k, n = centre.shape
    E_c = light_irradiance(centre, lights)                                    # (k, 3)
    E_k = light_irradiance(corners.reshape(-1, n), lights).reshape(k, 4, 3)
    return _excess(h, elements, E_c / np.pi, E_k / np.pi)


def _excess(h, elements, centre, corners):
    """(E, 3) what ``elements`` (k,) send beyond their corners' interpolation: albedo × the light
    arriving at their centres (k, 3) less the interpolation of albedo × the light at their
    corners (k, 4, 3); a translucent element's other side sends its transmittance's share (the
    inside of a lamp shade lit by a lamp on the floor: without it the room around a translucent
    pyramid was 2.5 % dark at 16 cm elements). 0 for the other elements."""
    ev = h.element_vertices[elements]
    w = _corner_weights(h)[elements]

    def sent(albedo):                                                     # albedo (R, 3)
        a = albedo[ev]                                                    # (k, 4, 3)
        return np.einsum("kc,kcj->kj", w, a) * centre - np.einsum("kc,kcj->kj", w, a * corners)

    beta = np.zeros((h.n_elements, 3))
    beta[elements] = sent(h.receiver_rho)
    if h.receiver_tau[ev].any():
        beta[_twin_elements(h, elements)] += sent(h.receiver_tau)
    return beta


def _mark_bubbles(h, mask, elements):
    """Set ``mask`` (E,) for ``elements`` with a bubble, and for the other side of the
    translucent ones (:func:`_excess` sends their share there)."""
    mask[elements] = True
    ev = h.element_vertices[elements]
    mask[_twin_elements(h, elements)[h.receiver_tau[ev].max(axis=(1, 2)) > 0]] = True


def _twin_elements(h, elements):
    """The elements on the other side of ``elements``."""
    E = h.n_elements
    return (np.asarray(elements, np.int64) + E // 2) % E


def _light_bubbles_that_count(h, cand, names, got):
    """The Blender lights' bubbles that count on the elements ``cand`` (k,): ``got`` is
    :meth:`_Rows.bright_light_bubbles`' (centre (k, l), corners (k, 4, l)) per unit power of the
    lights ``names``. A light's bubble on an element counts where its centre is lit and the
    light there differs from its corners' interpolation by at least :data:`_BUBBLE_MIN` of
    either, as for the emitters' (:func:`_bubbles_that_count`; colour-free, so a relight keeps
    them), and where the light is smooth there (every corner lit, the centre within
    :data:`_LIGHT_BUBBLE_MAX` of the interpolation); a light's centre value where it does not
    count is the interpolation (no bubble). Returns (elements (b,), names, centre (b, l),
    corners (b, 4, l)), or None where none counts."""
    centre, corners = got
    interp = np.einsum("kc,kcl->kl", _corner_weights(h)[cand], corners)
    big = np.abs(centre - interp) >= _BUBBLE_MIN * np.maximum(np.maximum(centre, interp), 1e-300)
    smooth = (corners > 0).all(axis=1) & \
        (np.abs(centre - interp) <= _LIGHT_BUBBLE_MAX * np.maximum(centre, interp))
    counts = big & smooth & (centre > 0)
    keep = counts.any(axis=1)
    if not keep.any():
        return None
    return cand[keep], tuple(names), np.where(counts, centre, interp)[keep], corners[keep]


def _light_bubble(h, bubble, lights):
    """(E, 3) the Blender lights' bubble coefficients β (see :func:`_bubble_light`): the
    albedo × direct radiance at each counted element's centre less the interpolation of its
    corners' there, at ``lights``' powers now; None if a light they were measured for is gone."""
    elements, names, centre, corners = bubble
    sub = None if lights is None else _lights_subset(lights, names)
    if sub is None:
        return None
    return _light_excess(h, elements, centre, corners, sub)


def _bubbles_that_count(got, cand, corners):
    """The bubbles (elements (b,), each pair's position among them, its emitting patch, its
    unit light) of :meth:`_Rows.bubble_direct`'s pairs ``got`` on the elements ``cand`` whose
    bubble is at least :data:`_BUBBLE_MIN` of their direct light (at unit emission, colour-free:
    a relight keeps them) — the sum over an element's pairs at its centre against ``corners``
    (k,), the interpolation of its corners' there — and whose centre some emitter lights: a
    shadow that covers the centre and not the corners is an edge, not a bulge (with those
    elements the Cornell box at 64 samples was 0.9203 % off Cycles, without them 0.9099 %).
    None where no bubble counts."""
    elem, patch, unit = got
    centre = np.bincount(elem, unit, minlength=len(cand))
    big = np.abs(centre - corners) >= _BUBBLE_MIN * np.maximum(np.maximum(centre, corners), 1e-300)
    keep = big[elem] & (centre[elem] > 0)
    if not keep.any():
        return None
    mine, pair = np.unique(elem[keep], return_inverse=True)
    return cand[mine], pair.ravel(), patch[keep], unit[keep]


def _bubble_light(h, bubble, inc_em):
    """(E, 3) the bubble coefficients β of ray gathering's lit elements
    (:data:`_BUBBLE_LIGHT_SAMPLES`): the direct radiance of the emitters at each element's
    centre (its albedo × ``bubble``'s unit light × their emission now) less the interpolation of
    its corners' there (their albedo × ``inc_em`` (R, 3), the emitters' light arriving); 0 for
    the other elements. ``bubble``: :func:`_bubbles_that_count`'s."""
    elements, pair, patch, unit = bubble
    light = unit[:, None] * h.patch_emission[patch]
    centre = np.stack([np.bincount(pair, light[:, c], minlength=len(elements))
                       for c in range(3)], axis=1)
    return _excess(h, elements, centre, inc_em[h.element_vertices[elements]])


def _contact_correction(h, data, lights=None, beta=None):
    """(n, 3) what the receivers on contact lines (:meth:`_Rows.contact_gather` ``data``) add
    to the radiance the solve gave them: for each ray that lands near (the floor right at a
    block's base), their albedo × (the emitters' direct light there, reflected by the surface it
    hits, less what the interpolation of that element's corners gave) / the rays. The solve's
    own answer carries everything else, its far field and the light of bright surfaces (a few
    contact rays meeting a lamp shade's inside would be noise). The Blender ``lights`` likewise,
    where ``data`` has their unit irradiance (at their powers now: a relight's). Before their
    albedo: incident light, radiance units."""
    n = len(data["positions"])
    col, wts = data["near_col"], data["near_wts"]
    if not len(col):
        return np.zeros((n, 3))
    Le = h.patch_emission[data["emitters"]]
    corner = np.zeros((h.n_receivers, 3))
    uc = data["corners"]
    near = data["near_direct"] @ Le
    at_corner = data["corner_direct"] @ Le
    if "near_light" in data and lights is not None:
        near = near + light_irradiance(data["near_light"], lights) / np.pi
        at_corner = at_corner + light_irradiance(data["corner_light"], lights) / np.pi
    corner[uc] = h.receiver_rho[uc] * at_corner
    w = wts[:, :, None]
    exact = (w * h.receiver_rho[col]).sum(axis=1) * near
    delta = exact - (w * corner[col]).sum(axis=1)
    if beta is not None and "near_element" in data:
        # (the table's rays there took the element's bubble too)
        delta -= data["near_bubble"][:, None] * beta[data["near_element"]]
    per = np.stack([np.bincount(data["near_row"], delta[:, c], minlength=n) for c in range(3)],
                   axis=1) / _CONTACT_RAYS
    return per


def _within_contact_budget(touching, count, n_emitters):
    """``touching`` (sorted) cut to about :data:`_CONTACT_MAX_RAYS` rays of
    :meth:`_Rows.contact_gather` (each receiver's rays and, at most, shadow rays from every one
    of them to every emitter), those with the most contact rays ``count`` first."""
    per = _CONTACT_RAYS * (1 + _CONTACT_LIGHT_SAMPLES * n_emitters)
    if len(touching) * per <= _CONTACT_MAX_RAYS:
        return touching
    most = np.argsort(-np.asarray(count), kind="stable")[:int(_CONTACT_MAX_RAYS // per)]
    return np.sort(touching[most])


def _ray_gathering(ctx, settings):
    """Ray gathering for large scenes: cost and memory linear in the receivers.

    1. Emitting patches shoot once with the analytic hybrid rows (their light arrives sharp, with
       its shadows), added to the Blender lights' direct light.
    2. Every receiver cluster (receivers sharing a point and normal) that has something to
       gather casts ``16 × visibility_samples`` cosine-weighted rays once — a rank-1 lattice,
       randomly shifted for each (:func:`_lattice`), from a hair farther inside its face than
       the emitters' rows (``Tolerances.gather_inset``: a concave edge's last millimetre) —
       (batched Embree passes on both threads); each hit adds 1/rays × its interpolation
       weights on the corners of the element it lands in (:meth:`_Rows.ray_corner_table`) — a
       sparse table of the receivers' form factors to the corners' radiance, colour-free like
       every row. A hit on a lit
       element also takes its bubble (:data:`_BUBBLE_LIGHT_SAMPLES`): the emitters' and the
       Blender lights' direct light inside it is not its corners' interpolation.
    3. Jacobi sweeps of the reflected light L_r = B + S(K L_r) through that table (emission
       excluded: step 1 carried it), each answer extrapolated to the series' limit
       (:func:`_extrapolated`), until the residual (the unshot power) or the extrapolated
       answer's change in a sweep falls below a tenth of ``settings.unshot_threshold``
       (:data:`_SWEEP_GOAL`).
    4. Receivers on contact lines — whose rays meet another surface where they start (a
       block's base on the floor) — get the emitters' and the Blender lights' direct light at
       the very points their near rays hit, not the interpolation of corners centimetres away
       or of corners on the base line, which the floor under the block shares
       (:func:`_contact_correction`); the table's answer keeps the rest.
    5. At a few rays a receiver, its gathered light (not the emitters' direct light) is
       averaged with its neighbours' within a radius that shrinks with the rays and with the
       distance to what stands close (:func:`_smoothing`).
    """
    h, rows, R, ev, w = ctx.h, ctx.rows, ctx.R, ctx.ev, ctx.w
    twin, valid = ctx.twin, ctx.valid
    t_start = time.perf_counter()
    t0 = time.perf_counter()
    # Receivers at one point with one normal (the corners that faces meeting at a vertex each
    # have) gather the same light: one of them gathers for all.
    saved = rows.saved.setdefault("ray_gather", {"rows": {}})
    if "clusters" not in saved:
        saved["clusters"] = receiver_clusters(h, rows.caster, rows.offset)
    rep, cluster = saved["clusters"]
    emitters = np.flatnonzero(h.patch_emission.max(axis=1) > 0)
    emission = h.receiver_emission
    # Past a few hundred emitting patches (an emissive furnace, a glowing wall of many faces)
    # analytic rows for each would be quadratic again: then the table gathers the emission too.
    table_emission = np.zeros_like(emission)
    if len(emitters) > ANALYTIC_EMITTERS:
        emitters = emitters[:0]
        table_emission = emission
    corner_em = h.patch_emission[h.element_patch][:, None, :] * valid
    reachable = ctx.lit | (h.receiver_emission.max(axis=1) > 0)
    inc_em = np.zeros((R, 3))
    batch = max(1, min(settings.shots_per_step, _step_cap(h)))
    em_rows = saved["rows"]           # emitter → its row to the clusters' receivers
    todo = np.array([p for p in emitters if int(p) not in em_rows], np.int64)
    for a in range(0, len(todo), batch):
        got = yield from in_background(rows.gather_rows, todo[a:a + batch], rep,
                                       fraction=0.2 * a / len(todo), message="emitters")
        em_rows.update(zip((int(p) for p in todo[a:a + batch]), got))
        done = min(a + batch, len(todo))
        yield Step(0.2 * done / len(todo), f"shot {done} of {len(todo)} emitters",
                   preview=lambda: np.maximum(ctx.L0, 0.0))
    if len(emitters):
        got = [em_rows[int(p)] for p in emitters]
        inc_em = (yield from in_background(_incident, got, corner_em, w, reachable, ev, R,
                                           fraction=0.2, message="emitters"))[rep][cluster]
    geo = None
    if "table" not in saved or "secondary" not in saved:
        # The first bounce by the geometry's light, not the colours: unit powers, unit emission,
        # no albedo (a relight keeps what it chose).
        geo = np.zeros(R) if ctx.unit_direct is None else np.asarray(ctx.unit_direct) / np.pi
        em_unit = np.zeros(R)
        if len(emitters):
            unit = np.where(h.patch_emission[h.element_patch] > 0, 1.0, 0.0)[:, None, :] * valid
            em_unit = _incident([em_rows[int(p)] for p in emitters], unit, w, reachable, ev,
                                R)[rep][cluster] @ LUMINANCE
            geo = geo + em_unit
    if "table" not in saved:
        n_rays = _GATHER_RAYS_PER_SAMPLE * int(settings.visibility_samples)
        openness, hits, lands, sealed = yield from in_background(rows.ray_openness, rep,
                                                                 _OPENNESS_RAYS,
                                                  fraction=0.2, message="casting gather rays")
        # Enclosed: most rays meet backs (under a block, inside a closed object; from in there the
        # floor under the block is a front, so "any front" would leak light in through it) — and
        # no light reaches it straight from a lamp: the inside of an open lamp shade, whose rays
        # meet its far side's back, is lit by its bulb.
        live = ((openness > 0.5) | (geo[rep] > 0))[cluster]
        # Receivers with nothing in front of them (a wall's outer side, a floor's underside: the
        # whole scene behind their plane) have nothing to gather: no table rows for them. Not
        # those whose probes merely all left the scene: a small bright thing in front (a lamp
        # shade's inside, lit by its bulb, seen from the wall beside it) is missed by 16 probes
        # at random, and its light with them.
        gatherers = np.flatnonzero((hits > 0) | _faces_scene(h, rep, rows.eps))
        # Receivers whose light lands on something (not only on a lamp) outside an enclosure
        # (most rays meet backs: inside a closed luminaire housing, whose light nobody sees —
        # its panel's emitting back a back too here).
        saved["sends"] = ((lands > 0) & (sealed > 0.25))[cluster]
        # Elements whose direct light bulges or sags between their corners (_BUBBLE_LIGHT_SAMPLES):
        # lit by an emitter, every corner open, not emitting themselves.
        saved["bubble"] = saved["light_bubble"] = bubble = None
        bubbles = not table_emission.any()
        if bubbles:
            open_ = np.where(rows.w > 0, live[ev], True).all(axis=1) \
                & (emission[ev].max(axis=(1, 2)) <= 0)
        if len(emitters) and bubbles:
            cand = np.flatnonzero(open_)
            got = yield from in_background(rows.bubble_direct, emitters, em_rows, rep[cluster],
                                           cand, fraction=0.2, message="element centres")
            if got is not None:
                corner_unit = (rows.w[cand] * em_unit[ev[cand]]).sum(axis=1)
                saved["bubble"] = _bubbles_that_count(got, cand, corner_unit)
            if saved["bubble"] is not None:
                bubble = np.zeros(h.n_elements, bool)
                _mark_bubbles(h, bubble, saved["bubble"][0])
        # …and the Blender lights' (a bulb's light pool on the ceiling above its shade).
        placed = _placed_lights(ctx.lights)
        if placed is not None and ctx.unit_direct is not None and bubbles:
            lit_corner = (np.asarray(ctx.unit_direct)[ev] > 0) & (rows.w > 0)
            cand = np.flatnonzero(open_ & lit_corner.any(axis=1))
            n_points = len(cand) + len(np.unique(ev[cand]))
            if len(cand) and n_points * len(placed) * int(settings.light_samples) \
                    <= _BUBBLE_MAX_RAYS:
                # Not refined in penumbras: a shadow's edge is no bulge, and does not count.
                got = yield from in_background(rows.bright_light_bubbles, placed, cand, False,
                                               fraction=0.2, message="element centres")
                saved["light_bubble"] = _light_bubbles_that_count(h, cand, placed.names, got)
            if saved["light_bubble"] is not None:
                if bubble is None:
                    bubble = np.zeros(h.n_elements, bool)
                _mark_bubbles(h, bubble, saved["light_bubble"][0])
        parts = yield from in_background(rows.ray_corner_table, rep[gatherers], n_rays,
                                         live, 11, bubble, fraction=0.2,
                                         message="casting gather rays")
        saved["table"] = [(gatherers[row].astype(np.int32), start, col, val)
                          for row, start, col, val, *_ in parts]
        saved["bubble_table"] = [(gatherers[b[0]].astype(np.int32),) + b[1:]
                                 for *_, b in parts if b is not None and len(b[0])]
        contact = np.zeros(len(rep), np.int64)
        contact[gatherers] = np.concatenate([p[4] for p in parts])
        reach = np.zeros(len(rep))
        reach[gatherers] = np.concatenate([p[5] for p in parts])
        saved["smooth"] = _smoothing(h, rep, cluster, ev, w, reach / n_rays, live[rep],
                                     n_rays)
        del parts
        # Open receivers on a contact line (a block's base): the direct light where they touch.
        saved["contact"] = None
        touching = gatherers[(contact[gatherers] > _CONTACT_SHARE * n_rays)
                             & live[rep[gatherers]]]
        if len(touching) and not ctx.translucent and not table_emission.any() \
                and len(emitters) <= _CONTACT_EMITTERS:
            lights = ctx.lights
            touching = _within_contact_budget(touching, contact[touching], len(emitters)
                                              + (0 if lights is None else len(lights)))
            saved["contact"] = yield from in_background(
                rows.contact_gather, touching, rep[touching], emitters, live, lights,
                ctx.environment, fraction=0.45, message="contact lines")
        yield Step(0.5, f"{sum(len(p[3]) for p in saved['table']) / 1e6:.1f} M form factors from "
                   f"{len(gatherers) * n_rays / 1e6:.0f} M rays",
                   preview=lambda: np.maximum(ctx.L0, 0.0))
    table = saved["table"]
    rows.seconds += time.perf_counter() - t0
    rows.computed += len(todo)

    def incident(Lr):
        return _table_incident(table, Lr, len(rep), rows.pool)[cluster]

    beta = None
    if saved.get("bubble") is not None:
        # The emitters' direct light inside the elements the table's rays land in, beyond the
        # interpolation of their corners (_BUBBLE_LIGHT_SAMPLES); a relight's colours.
        beta = _bubble_light(h, saved["bubble"], inc_em)
    # Surfaces the first bounce leaves far brighter than the room (_BRIGHT) — a lamp shade's
    # inside next to its bulb, a block's top close under a ceiling light — shoot that light
    # with analytic rows, as the emitters do, and the table gathers only the rest of their
    # radiance: through the table a small, very bright surface is a few hits among a
    # receiver's rays, noise on every wall it lights. Chosen once (a relight keeps the bake's
    # choice, and its rows: no rays).
    if "secondary" not in saved:
        saved["secondary"] = _bright_patches(h, np.where(saved["sends"], geo, 0.0), ctx.w)
    second = saved["secondary"]
    if saved.get("light_bubble") is not None:
        # The same for the Blender lights' direct light, at their powers now — but not on the
        # bright surfaces, whose rows send their bubbles (_bright_bubble).
        more = _light_bubble(h, saved["light_bubble"], ctx.lights)
        if more is not None:
            more[np.isin(h.element_patch, second)] = 0.0
            beta = more if beta is None else beta + more
    if beta is not None:
        inc_em = np.maximum(inc_em + _table_incident(saved["bubble_table"], beta, len(rep),
                                                     rows.pool)[cluster], 0.0)
    B = ctx.L0 - emission + _scatter(h, inc_em, twin)      # reflected light without the table
    K_emission = None
    if table_emission.any():
        # The emission the table carries (no emitter shot analytically), gathered once.
        K_emission = incident(table_emission)
        B = B + _scatter(h, K_emission, twin)
        inc_em = inc_em + K_emission
    theirs = np.zeros(0, np.int64)        # their corners: the rows carry what these hold
    bright_rows = bright_delta = None
    if len(second):
        todo = np.array([p for p in second if int(p) not in em_rows], np.int64)
        for a in range(0, len(todo), batch):
            got = yield from in_background(rows.gather_rows, todo[a:a + batch], rep, True,
                                           fraction=0.2, message="bright surfaces")
            em_rows.update(zip((int(p) for p in todo[a:a + batch]), got))
        mine = np.isin(h.element_patch, second)
        theirs = np.unique(ev[mine][w[mine] > 0])
        bright_rows = [em_rows[int(p)] for p in second]
        bright_valid = np.where(mine[:, None, None], valid, 0.0)
        bright_elements = np.flatnonzero(mine)
        rows.computed += len(todo)
        if "bright_bubble" not in saved:
            # The Blender lights' direct light inside the bright elements (a bulb's light on
            # its shade's inside bulges between two rings of corners), chosen once.
            saved["bright_bubble"] = None
            placed = _placed_lights(ctx.lights)
            if placed is not None and not ctx.translucent:
                got = yield from in_background(rows.bright_light_bubbles, placed,
                                               bright_elements, fraction=0.2,
                                               message="bright surfaces")
                saved["bright_bubble"] = (placed.names,) + got
        bright_delta = _bright_bubble(h, bright_elements, saved["bright_bubble"], ctx.lights)
        if bright_delta is not None:      # the same every sweep: on their valid corners, once
            bright_delta = bright_delta[:, None, :] * bright_valid[bright_elements]

    def on_bright(Lr):
        """The bright surfaces' radiance ``Lr`` on their corners, 0 elsewhere (R, 3)."""
        D = np.zeros((R, 3))
        D[theirs] = Lr[theirs]
        return D

    def from_bright(Lr):
        """What the bright surfaces' rows bring every receiver (R, 3) of their radiance ``Lr`` —
        all of it, every sweep: what the table would gather of them is the first bounce's noise
        again, a lamp shade's inside lit by its own other side (Office RG 64: ±10 % spots on
        every wall that sees into the shade)."""
        if bright_rows is None:
            return 0.0
        corner = Lr[ev] * bright_valid
        if bright_delta is not None:
            corner[bright_elements] += bright_delta
        return _incident(bright_rows, corner, w, reachable, ev, R,
                         elements=bright_elements)[rep][cluster]

    # Table passes, each as long as a sweep: on a worker thread, as the sweeps are.
    rest = yield from in_background(
        _rest_share, incident, on_bright, bright_rows, bright_valid if bright_rows else None,
        w, reachable, ev, R, rep, cluster, bright_elements if bright_rows else None,
        fraction=0.5, message="bright surfaces")
    Lr = B.copy()

    def residual(Lr):
        KL = rest * incident(Lr - on_bright(Lr)) + from_bright(Lr)
        return KL, B + _scatter(h, KL, twin) - Lr

    KL, res = yield from in_background(residual, Lr, fraction=0.5, message="sweep 0")
    gathers = ctx.lit | (_scatter(h, inc_em + KL, twin).max(axis=1) > 0)
    # A sweep counts as every patch shot once, as for the full-matrix solvers, but as at most
    # 1000 shots (a large scene's sweep costs its table's entries, not its patches' rows).
    max_sweeps = max(1, settings.max_shots // max(min(h.n_patches, 1000), 1))
    limited = False                       # stopped at the sweep or time limit
    sweeps = 0
    power = ctx.rw @ res                  # (3,) the residual's power, signed
    final = previous = None
    while True:
        L = emission + Lr
        unshot_abs = ctx.rw @ np.abs(res)
        landed = ctx.rw @ (inc_em + KL)
        escaped = float((ctx.rw @ L - landed) @ LUMINANCE)
        kept = ctx.emitted - escaped
        left = float(unshot_abs @ LUMINANCE)
        goal = settings.unshot_threshold * _SWEEP_GOAL * kept
        if ctx.emitted <= 0 or left <= goal:
            break
        # The extrapolated answer moved less than the goal in the last sweep: what is left is
        # the extrapolation's own error, and that is already below the goal.
        # In a white room the answer is the emitted power × 1/(1 − ρ), a thousand times it at
        # ρ = 0.999, and the extrapolation settles to a part in 10⁵ of the answer, never to a
        # thousandth of the emitted power: so it may also stop once its change is a tenth of
        # the goal relative to the answer (first to fire only where the albedo is high).
        if previous is not None:
            change = ctx.rw @ np.abs(final - previous)
            moved = float(change @ LUMINANCE)
            if moved <= goal:
                unshot_abs, left = change, moved
                break
            answer = float((ctx.rw @ np.abs(final - emission)) @ LUMINANCE)
            if moved <= _WHITE_GOAL * goal / max(kept, 1e-300) * answer:
                # Reported as the power whose series would move the answer as much.
                scale = kept / max(answer, 1e-300)
                unshot_abs, left = change * scale, moved * scale
                break
        if sweeps >= max_sweeps or time.perf_counter() - t_start > settings.max_seconds:
            limited = True
            break
        Lr = Lr + res
        sweeps += 1
        KL, res = yield from in_background(residual, Lr, fraction=0.5, message=f"sweep {sweeps}")
        _trim_heap()
        gathers |= _scatter(h, KL, twin).max(axis=1) > 0
        power, last = ctx.rw @ res, power
        previous, final = final, _extrapolated(emission + Lr, res, last, power, ctx.max_albedo)
        frac = 0.5 + 0.5 * _progress_fraction(left, max(kept, 1e-300),
                                              settings.unshot_threshold * _SWEEP_GOAL)
        yield Step(frac, f"sweep {sweeps}, unshot {min(left / max(kept, 1e-300), 1.0):.2%}"
                   + _eta(t_start, frac), unshot_fraction=left / max(kept, 1e-300),
                   preview=lambda: np.maximum(emission + Lr + res, 0.0))
    if final is not None and sweeps:
        # The books of the extrapolated answer, not of the last sweep's (at ρ = 0.999 that
        # had absorbed 2 % of the light and left the rest 'unshot'): one more pass.
        KL, res = yield from in_background(residual, final - emission, fraction=0.5,
                                           message="energy balance")
        escaped = float((ctx.rw @ final - ctx.rw @ (inc_em + KL)) @ LUMINANCE)
        Lr = final - emission - res
    KL_all = inc_em + KL
    absorbed = float((ctx.rw @ (KL_all * (1 - ctx.albedo))) @ LUMINANCE)
    L = emission + Lr
    lum_e = h.element_area * np.einsum("ek,ek->e", w, (L @ LUMINANCE)[ev])
    shot = np.bincount(h.element_patch, lum_e, minlength=h.n_patches)
    if final is None:                     # no sweep: the ambient term spreads the residual
        final, amb_power = L + res, ctx.rw[gathers] @ res[gathers]
    else:
        amb_power = np.zeros(3)
    smooth = saved.get("smooth")
    if smooth is not None:
        # The table's gathered light, averaged over neighbouring clusters where its noise is
        # larger than its detail (:func:`_smoothing`); the emitters' direct light stays sharp.
        x = _table_incident(table, final - emission + table_emission - on_bright(final - emission),
                            len(rep), rows.pool)
        final = final + _scatter(h, (_smoothed(smooth, x) - x)[cluster], twin)
    contact = saved.get("contact")
    if contact is not None and not limited:
        # The contact lines' receivers: the emitters' direct light where their rays touch other
        # surfaces (shown values only: the books above stay the table's).
        mine = np.full(len(rep), -1)
        mine[contact["positions"]] = np.arange(len(contact["positions"]))
        members = np.flatnonzero(mine[cluster] >= 0)
        final = final.copy()
        final[members] += h.receiver_rho[members] * \
            _contact_correction(h, contact, ctx.lights, beta)[mine[cluster[members]]]
    return ctx.finish(final, gathers, amb_power, ctx.rw @ res, unshot_abs,
                      absorbed, escaped, settings, shot=shot, solver="RAY_GATHER",
                      shots=len(emitters), steps=sweeps)


#: A surface (an input face's side) shoots its first bounce analytically in ray gathering when
#: its mean radiance after the direct light is this many times the lit surfaces' mean: a lamp
#: shade's inside, and what stands close under a ceiling light — the four faces of the Cornell
#: box's tall block's top, 22 cm under its lamp, gathered through the table, were noise on every
#: wall and the ceiling (at 10×, none of them: 16 samples 1.31 % off Cycles, 4 samples 2.10 %;
#: at 4× 0.87 % and 1.39 %; at 2×, more faces, 0.96 %; boxes and office choose the same, the
#: floor plan a few more: 85.3 → 85.8 M rays, the same time) …
_BRIGHT = 4.0
#: … the brightest first, up to this many patches; their rows carry coefficients on each
#: element's corners (:meth:`_Rows._far_field`), as a hot spot's visible part is not its mean.
_BRIGHT_PATCHES = 256


#: The extrapolation may stop when its last change is this share of the goal, relative to the
#: answer (see :func:`_ray_gathering`).
_WHITE_GOAL = 0.1


def _rest_share(incident, on_bright, bright_rows, bright_valid, w, reachable, ev, R, rep,
                cluster, elements=None):
    """(R, 1) the factor on what each receiver gathers through the table from everything but
    the bright surfaces, so that it and the bright surfaces' analytic rows together see as much
    as the receiver's rays do: (table − bright rows) / (table − table's bright part). Why: the
    rows and the table's hits on a bright surface differ by the table's noise (up to 2 % of a
    receiver's view in a room), and a white room's light is that sum to the thousandth power —
    at ρ = 0.999 the iteration decayed by 0.99905 a sweep, faster than any albedo allows, and
    never settled. 1 where there are no bright rows."""
    if bright_rows is None:
        return np.ones((R, 1))
    one = np.ones((R, 3))
    table = incident(one)[:, :1]
    table_bright = incident(on_bright(one))[:, :1]
    rows = _incident(bright_rows, one[ev] * bright_valid, w, reachable, ev, R,
                     elements=elements)[rep][cluster][:, :1]
    other = table - table_bright
    return np.where(other > 0, np.clip(table - rows, 0.0, None) / np.where(other > 0, other, 1.0),
                    1.0)


def _bright_patches(h, light, w, factor=None, cap=_BRIGHT_PATCHES):
    """(n,) int64 non-emitting patches on the faces (one side each) whose mean ``light`` (R,)
    — the irradiance the geometry gives them — is at least ``factor`` × the area-weighted mean
    of the lit faces (``light`` is 0 where it would leave the scene: a ceiling's top side above
    its lamp)."""
    factor = _BRIGHT if factor is None else factor
    F = len(h.grid.corners)
    E0 = h.n_elements // 2
    P0 = h.n_patches // 2
    lum = np.einsum("ek,ek->e", w, np.asarray(light, np.float64)[h.element_vertices])
    group = h.element_face + F * (np.arange(h.n_elements) >= E0)
    power = np.bincount(group, h.element_area * lum, minlength=2 * F)
    area = np.bincount(group, h.element_area, minlength=2 * F)
    lit = power > 0
    if not lit.any():
        return np.zeros(0, np.int64)
    mean = power[lit].sum() / area[lit].sum()
    bright = np.flatnonzero(power > factor * mean * np.maximum(area, 1e-300))
    ranked = bright[np.argsort(-power[bright], kind="stable")]
    rank = np.full(2 * F, -1)
    rank[ranked] = np.arange(len(ranked))
    # Whole faces, the brightest first, until the next would pass ``cap`` patches.
    p_rank = rank[h.patch_face + F * (np.arange(h.n_patches) >= P0)]
    p_rank[h.patch_emission.max(axis=1) > 0] = -1
    count = np.bincount(p_rank[p_rank >= 0], minlength=len(ranked))
    taken = int(np.searchsorted(np.cumsum(count), cap, side="right"))
    return np.flatnonzero((p_rank >= 0) & (p_rank < taken)).astype(np.int64)


def _extrapolated(L, res, last, power, max_albedo):
    """(R, 3) the radiance a Jacobi iteration tends to, from its current value ``L`` and
    residual ``res`` (R, 3): the residual settles into the slowest mode, which every sweep
    scales by λ (about the mean albedo), so the rest of the series is res · 1/(1 − λ), band by
    band, λ the ratio of the residual's power ``power`` (3,) to the sweep before's ``last``.
    Receiver by receiver where the residual lies — not spread evenly as an ambient term, which
    misplaces it (Cornell box, 64 samples: 1.92 % → 1.54 % off Cycles at the default 1 %).
    λ is bounded by the scene's largest albedo (3,), not by a fixed 0.99: a white room of
    ρ = 0.999 needs the full 1/(1 − λ) = 1000 (clipped at 0.99 it stopped at a tenth)."""
    lam = np.where(last > 0, power / np.where(last > 0, last, 1.0), 0.0)
    return L + res / (1.0 - np.clip(lam, 0.0, max_albedo))[None, :]


def gather(h, radiance, receivers, direct_irradiance, caster, settings, ambient=None,
           reached=None, should_cancel=None, tol=TOLERANCES):
    """Final gather at ``receivers``: their exitant radiance from every patch at once.

    Used after adaptive subdivision (Cohen et al. 1986): the new element vertices gather the
    converged radiance of every shooter's elements instead of re-solving.

    Parameters
    ----------
    h : Hierarchy
    radiance : (R, 3) float64 — current exitant radiance at every receiver (shooters' corners;
        the gathering receivers' own entries are only used through the shooters they belong to)
    receivers : (n,) int64 — receivers to gather at; both sides of each must be included when
        their material transmits
    direct_irradiance : (n, 3) float64 — Blender lights' irradiance at ``receivers``
    ambient : (3,) float64 or None — Cohen's ambient radiance of the solve, added where light
        reached
    reached : (R,) bool or None — receivers that light reached (for the near-field corner mask)

    Returns
    -------
    (n, 3) float64 exitant radiance at ``receivers``.
    """
    return drive(gather_steps(h, radiance, receivers, direct_irradiance, caster, settings,
                              ambient, reached, tol), should_cancel=should_cancel)


def gather_steps(h, radiance, receivers, direct_irradiance, caster, settings, ambient=None,
                 reached=None, tol=TOLERANCES):
    """:func:`gather` in steps: one batch of shooting patches per ``next()``."""
    receivers = np.asarray(receivers, np.int64)
    R = h.n_receivers
    if len(receivers) == 0:
        return np.zeros((0, 3))
        yield  # a generator even then
    rng = np.random.default_rng(settings.seed + 7)
    rows = _Rows(h, caster, settings, tol, rng)
    ev = h.element_vertices
    w = _corner_weights(h)
    corner = radiance[ev] * (w[:, :, None] > 0)
    reachable = (radiance.max(axis=1) > 0) if reached is None else reached
    incident = np.zeros((R, 3))
    batch = max(1, settings.shots_per_step * 4)
    patches = np.flatnonzero(np.bincount(h.element_patch, (corner.max(axis=(1, 2)) > 0),
                                         minlength=h.n_patches) > 0)
    try:
        for a in range(0, len(patches), batch):
            got = yield from in_background(rows.gather_rows, patches[a:a + batch], receivers,
                                           fraction=a / len(patches), message="gathering")
            incident += _incident(got, corner, w, reachable, ev, R)
            done = min(a + batch, len(patches))
            yield Step(done / len(patches), f"gathered from {done} of {len(patches)} patches")
    finally:
        if rows.pool is not None:
            rows.pool.shutdown(wait=False)
    full = np.zeros((R, 3))
    full[receivers] = direct_irradiance / np.pi
    incident += full
    twin = _twin(h)
    out = h.receiver_emission + _scatter(h, incident, twin)
    if ambient is not None:
        lit = incident.max(axis=1) > 0
        out = out + np.where(lit[:, None], (h.receiver_rho + h.receiver_tau)
                             * np.asarray(ambient)[None, :], 0.0)
    return out[receivers]
