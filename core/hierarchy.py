"""Faces → patches (shooters) → elements (receivers) in a quadtree, both sides of every face.

Every input face gets a base grid — quads bilinearly into ``nu × nv`` cells, triangles
barycentrically into ``n²`` triangles — whose cells are the level-0 elements; patches are blocks of
them (Cohen, Greenberg, Immel, Brock 1986: patches shoot, elements receive). Elements are split in
a quadtree where the light changes fast (quads → 4 quads, triangles → 4 triangles at their edge
midpoints), to at most ``max_depth`` levels.

All element corners live on one integer lattice per face, ``2**max_depth`` lattice steps per base
cell, so an element vertex is shared exactly by every element that has it (no floating-point
matching), and a vertex of a finer element lying on a coarser neighbour's edge (a T-vertex) is
known to that neighbour: :meth:`Hierarchy.element_outline` walks an element's boundary with them, so
output meshes are conforming (no cracks, no leaks along seams).

Each face has two sides (Cycles lights both sides of a surface independently): side 0 faces along
the face normal, side 1 against it, with their own patches, elements and receivers in the same
layout — receiver ``r + R0`` is the other side of receiver ``r``.

Receivers are the element vertices of each face (shared by that face's elements, not across
faces), inset a hair into the face so that a vertex on a contact edge takes the limit from inside
its face.
"""
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from .formfactor import polygon_normals
from .textures import with_textures
from .tolerances import TOLERANCES

#: Deepest quadtree level a hierarchy can hold (the lattice has 2**MAX_DEPTH steps per base cell).
MAX_DEPTH = 8


@dataclass(frozen=True)
class FaceGrid:
    """The fixed part of a hierarchy: each input face's base grid and the patches on it.

    Attributes
    ----------
    corners : (F, 4, 3) float64 — face corners (triangles: 4th repeats the 1st)
    is_quad : (F,) bool
    normal : (F, 3) float64 — unit face normals
    nu, nv : (F,) int64 — base cells along u and v (triangles: ``nu == nv == n``)
    depth : int — lattice steps per base cell are ``2**depth``
    patch_polygon : (P0, 4, 3) float64 — side-0 patches, counter-clockwise around the normal
    patch_face : (P0,) int64
    """

    corners: np.ndarray
    is_quad: np.ndarray
    normal: np.ndarray
    nu: np.ndarray
    nv: np.ndarray
    depth: int
    patch_polygon: np.ndarray
    patch_face: np.ndarray

    @property
    def scale(self) -> int:
        return 1 << self.depth

    @property
    def width(self) -> int:
        """Bound on a lattice coordinate + 1, for integer keys."""
        return int(max(self.nu.max(initial=1), self.nv.max(initial=1))) * self.scale + 1

    def triangles(self):
        """The faces as triangles for the ray caster: (t, 3, 3) and the face of each (t,).

        Every face's (0, 1, 2) first, then the (0, 2, 3) halves of the quads."""
        c = self.corners
        quads = np.flatnonzero(self.is_quad)
        tris = np.concatenate([c[:, [0, 1, 2]], c[quads][:, [0, 2, 3]]])
        return tris, np.concatenate([np.arange(len(c)), quads])

    def lattice_to_world(self, face, A, B):
        """World points of lattice coordinates ``(A, B)`` on ``face`` (all (k,))."""
        c = self.corners[face]
        S = self.scale
        q = self.is_quad[face]
        u = A / (self.nu[face] * S)
        v = B / (self.nv[face] * S)
        u3, v3 = u[:, None], v[:, None]
        quad = ((1 - u3) * (1 - v3) * c[:, 0] + u3 * (1 - v3) * c[:, 1] + u3 * v3 * c[:, 2]
                + (1 - u3) * v3 * c[:, 3])
        tri = c[:, 0] + u3 * (c[:, 1] - c[:, 0]) + v3 * (c[:, 2] - c[:, 0])
        return np.where(q[:, None], quad, tri)

    def hit_to_lattice(self, face, second, u, v, points):
        """Float lattice coordinates (k, 2) of ray hits on ``face`` from Embree's barycentrics.

        ``second``: the hit is on a quad's (0, 2, 3) triangle; ``u``, ``v``: weights of that
        triangle's second and third vertex. Exact for triangles and parallelograms; other quads
        fall back to :meth:`world_to_lattice` on ``points`` (k, 3)."""
        q = self.is_quad[face]
        u, v = clamped_barycentrics(u, v)
        s = np.where(q & ~second, u + v, u)
        t = np.where(q & second, u + v, v)
        S = self.scale
        out = np.stack([s * self.nu[face] * S, t * self.nv[face] * S], axis=1)
        bent = np.flatnonzero(self.bent[face])
        if len(bent):
            # Newton from the parallelogram's answer: three steps reach what eight from the
            # centre do (these quads are nearly flat parallelograms; it converges quadratically).
            out[bent] = self.world_to_lattice(face[bent], points[bent],
                                              guess=(s[bent], t[bent]), steps=3)
            out[bent, 0] = np.clip(out[bent, 0], 0.0, self.nu[face[bent]] * S)
            out[bent, 1] = np.clip(out[bent, 1], 0.0, self.nv[face[bent]] * S)
        return out

    @cached_property
    def bent(self):
        """(F,) bool: quads that are not parallelograms (their lattice is not affine)."""
        c = self.corners
        skew = np.linalg.norm(c[:, 0] + c[:, 2] - c[:, 1] - c[:, 3], axis=1)
        size = np.linalg.norm(c[:, 2] - c[:, 0], axis=1)
        return self.is_quad & (skew > 1e-9 * np.maximum(size, 1e-300))

    def world_to_lattice(self, face, points, guess=None, steps=8):
        """Float lattice coordinates (k, 2) of world ``points`` (k, 3) lying on ``face`` (k,).

        Quads invert their bilinear map by ``steps`` Newton steps from ``guess`` ((k,), (k,)
        unit face coordinates; default the centre)."""
        c = self.corners[face]
        q = self.is_quad[face]
        n = self.normal[face]
        # Face-plane 2D frame.
        e1 = c[:, 1] - c[:, 0]
        t1 = e1 / np.maximum(np.linalg.norm(e1, axis=1), 1e-300)[:, None]
        t2 = np.cross(n, t1)

        def flat(x):
            d = x - c[:, 0]
            return np.stack([np.einsum("ij,ij->i", d, t1), np.einsum("ij,ij->i", d, t2)], axis=1)

        p = flat(points)
        a1, a2, a3 = flat(c[:, 1]), flat(c[:, 2]), flat(c[:, 3])
        # Triangles: solve p = u·a1 + v·a2 (2×2).
        det = a1[:, 0] * a2[:, 1] - a1[:, 1] * a2[:, 0]
        det = np.where(np.abs(det) > 0, det, 1e-300)
        tu = (p[:, 0] * a2[:, 1] - p[:, 1] * a2[:, 0]) / det
        tv = (a1[:, 0] * p[:, 1] - a1[:, 1] * p[:, 0]) / det
        # Quads: Newton on the bilinear map from the quad's centre (quad rows only).
        u, v = tu, tv
        qi = np.flatnonzero(q)
        if len(qi):
            a1, a3, pq = a1[qi], a3[qi], p[qi]
            b = -(a1 - a2[qi] + a3)  # p(u,v) = u·a1 + v·a3 + u v (a2 − a1 − a3)
            uq = np.full(len(qi), 0.5) if guess is None else np.asarray(guess[0], np.float64)[qi]
            vq = np.full(len(qi), 0.5) if guess is None else np.asarray(guess[1], np.float64)[qi]
            for _ in range(steps):
                r = uq[:, None] * a1 + vq[:, None] * a3 + (uq * vq)[:, None] * b - pq
                ju = a1 + vq[:, None] * b
                jv = a3 + uq[:, None] * b
                dj = ju[:, 0] * jv[:, 1] - ju[:, 1] * jv[:, 0]
                dj = np.where(np.abs(dj) > 0, dj, 1e-300)
                uq = uq - (r[:, 0] * jv[:, 1] - r[:, 1] * jv[:, 0]) / dj
                vq = vq - (ju[:, 0] * r[:, 1] - ju[:, 1] * r[:, 0]) / dj
            u = u.copy()
            v = v.copy()
            u[qi] = uq
            v[qi] = vq
        S = self.scale
        return np.stack([u * self.nu[face] * S, v * self.nv[face] * S], axis=1)


@dataclass(frozen=True)
class Leaves:
    """The quadtree's leaves (the elements of side 0), sorted by face.

    A leaf at ``level`` is cell ``(i, j)`` of its face's base grid subdivided ``level`` times; for
    triangles ``down`` says whether it is the inverted triangle of that cell
    (corners ``(i+1, j), (i+1, j+1), (i, j+1)``) rather than the upright one
    (``(i, j), (i+1, j), (i, j+1)``). Each leaf belongs to the side-0 patch ``patch``.
    """

    face: np.ndarray
    level: np.ndarray
    i: np.ndarray
    j: np.ndarray
    down: np.ndarray
    patch: np.ndarray

    def __len__(self):
        return len(self.face)

    def take(self, idx):
        return Leaves(*(a[idx] for a in (self.face, self.level, self.i, self.j, self.down, self.patch)))

    @staticmethod
    def concat(parts):
        return Leaves(*(np.concatenate([getattr(p, k) for p in parts])
                        for k in ("face", "level", "i", "j", "down", "patch")))


def clamped_barycentrics(u, v):
    """Embree's barycentrics (u, v) of hits kept inside their triangle: on an edge they can fall
    a float32 hair outside it (−1e-7), and such a hit would find no element and be lost."""
    u, v = np.maximum(u, 0.0), np.maximum(v, 0.0)
    over = np.maximum(u + v, 1.0)
    return u / over, v / over


def bilinear_weights(s, t):
    """(k, 4) bilinear weights of the corners (0,0), (1,0), (1,1), (0,1) at unit-square (s, t)."""
    return np.stack([(1 - s) * (1 - t), s * (1 - t), s * t, (1 - s) * t], axis=1)


def bubble_weights(is_quad, w):
    """(k,) an element's bubble function — 1 at its centre, 0 at its corners — at points with
    corner weights ``w`` (k, 4) (bilinear on a quad, barycentric on its triangles or on a
    triangle, the fourth 0): the shape of what interpolating the corners misses of light that
    varies quadratically inside the element, scaled to 1 at the centre. On a quad, (s, t) its
    unit square, 2·s(1−s) + 2·t(1−t) (mean 2/3): of a peak or a sag a·x² + b·y² on [−1, 1]² the
    bilinear interpolation misses a(1 − x²) + b(1 − y²) — not zero along the edges, whose
    corners carry the light but not its curve between them — the bubble exactly for a round
    one (a = b), and in any proportion with the bubble's mean. On a triangle
    3·(b₀b₁ + b₁b₂ + b₂b₀) (mean 3/4): the linear interpolation misses Σ bᵢbⱼ|vᵢ − vⱼ|² of −|x|²,
    the bubble on an equilateral one.
    Measured on the Cornell box against the product 16·s(1−s)·t(1−t) (zero on the edges, mean
    4/9): ray gathering 16 / 64 samples 0.878 / 0.685 → 0.866 / 0.670 % off Cycles."""
    s = w[:, 1] + w[:, 2]
    t = w[:, 2] + w[:, 3]
    quad = 2.0 * s * (1.0 - s) + 2.0 * t * (1.0 - t)
    tri = 3.0 * (w[:, 0] * w[:, 1] + w[:, 1] * w[:, 2] + w[:, 2] * w[:, 0])
    return np.maximum(np.where(is_quad, quad, tri), 0.0)


def _leaf_lattice(grid, leaves):
    """(E0, 4, 2) int64 lattice corners of leaves (triangles repeat their first corner)."""
    s = (grid.scale >> leaves.level.astype(np.int64))
    i, j = leaves.i * s, leaves.j * s
    i1, j1 = i + s, j + s
    quad = np.stack([np.stack([i, j], 1), np.stack([i1, j], 1), np.stack([i1, j1], 1),
                     np.stack([i, j1], 1)], axis=1)
    up = np.stack([np.stack([i, j], 1), np.stack([i1, j], 1), np.stack([i, j1], 1),
                   np.stack([i, j], 1)], axis=1)
    dn = np.stack([np.stack([i1, j], 1), np.stack([i1, j1], 1), np.stack([i, j1], 1),
                   np.stack([i1, j], 1)], axis=1)
    q = grid.is_quad[leaves.face]
    return np.where(q[:, None, None], quad, np.where(leaves.down[:, None, None], dn, up))


def _vertex_key(grid, face, A, B):
    W = grid.width
    return (face.astype(np.int64) * W + A) * W + B


def _leaf_key(grid, face, level, i, j, down):
    W = grid.width
    return ((((face.astype(np.int64) * (MAX_DEPTH + 1) + level) * W + i) * W + j) * 2
            + down.astype(np.int64))


@dataclass(frozen=True)
class Hierarchy:
    """Patches, elements and receivers of both sides of every face.

    Index ranges: side ``s`` of the arrays below holds the second half (``s = 1``) or first half
    (``s = 0``); ``P = 2·P0`` patches, ``E = 2·E0`` elements, ``R = 2·R0`` receivers.

    Attributes
    ----------
    patch_polygon : (P, 4, 3) float64 — counter-clockwise around ``patch_normal``; triangles
        repeat their first vertex
    patch_is_quad : (P,) bool
    patch_normal : (P, 3) float64
    patch_area : (P,) float64
    patch_size : (P,) float64 — longest edge
    patch_face : (P,) int64 — input face
    patch_side : (P,) int8
    patch_rho, patch_emission : (P, 3) float64 — reflectance and emitted radiance
    element_vertices : (E, 4) int64 — receiver ids at the element's corners; triangles repeat
        their first
    element_nverts : (E,) int8 — 3 or 4
    element_patch : (E,) int64
    element_area : (E,) float64
    element_face : (E,) int64
    element_level : (E,) int8 — quadtree depth (0 = base cell)
    receiver_position : (R, 3) float64 — on the surface (un-inset), for output meshes
    receiver_point : (R, 3) float64 — inset into its faces: where form factors are evaluated
    receiver_gather_point : (R, 3) float64 — inset farther (``Tolerances.gather_inset``): where
        ray gathering's rays to the other surfaces start
    receiver_normal : (R, 3) float64 — unit, the side's normal
    receiver_rho : (R, 3) float64 — diffuse reflectance
    receiver_tau : (R, 3) float64 — diffuse transmittance (light arriving on this side that
        leaves from the other)
    receiver_emission : (R, 3) float64
    receiver_key : (R0,) int64 — sorted lattice keys of the side-0 receivers
    corner_receiver : (F, 4, 2) int64 — receiver at each input face corner, per side; −1 pad
    face_elements : (F + 1,) int64 — CSR offsets: side-0 elements of face f are
        ``face_elements[f]:face_elements[f+1]`` (side 1: the same + E0)
    grid : FaceGrid
    leaves : Leaves — the side-0 elements' place in the quadtree
    element_size, patch_size_target, diagonal : float
    """

    patch_polygon: np.ndarray
    patch_is_quad: np.ndarray
    patch_normal: np.ndarray
    patch_area: np.ndarray
    patch_size: np.ndarray
    patch_face: np.ndarray
    patch_side: np.ndarray
    patch_rho: np.ndarray
    patch_emission: np.ndarray
    element_vertices: np.ndarray
    element_nverts: np.ndarray
    element_patch: np.ndarray
    element_area: np.ndarray
    element_face: np.ndarray
    element_level: np.ndarray
    receiver_position: np.ndarray
    receiver_point: np.ndarray
    receiver_gather_point: np.ndarray
    receiver_normal: np.ndarray
    receiver_rho: np.ndarray
    receiver_tau: np.ndarray
    receiver_emission: np.ndarray
    receiver_key: np.ndarray
    corner_receiver: np.ndarray
    face_elements: np.ndarray
    grid: FaceGrid
    leaves: Leaves
    element_size: float
    patch_size_target: float
    diagonal: float

    @property
    def n_patches(self) -> int:
        return len(self.patch_area)

    @property
    def n_elements(self) -> int:
        return len(self.element_area)

    @property
    def n_receivers(self) -> int:
        return len(self.receiver_point)

    @cached_property
    def _leaf_index(self):
        """(order, sorted keys) of the leaves' lattice keys, for :meth:`locate`."""
        keys = _leaf_key(self.grid, self.leaves.face, self.leaves.level, self.leaves.i,
                         self.leaves.j, self.leaves.down)
        order = np.argsort(keys)
        return order, keys[order]

    def locate_points(self, face, points):
        """:meth:`locate` for world ``points`` (k, 3) on ``face`` (k,); element −1 where the
        face is −1 (an input face cut away whole, see :mod:`core.imprint`)."""
        face = np.asarray(face, np.int64)
        ok = face >= 0
        f = np.where(ok, face, 0)
        elem, weights = self.locate(f, self.grid.world_to_lattice(f, points))
        return np.where(ok, elem, -1), weights

    def locate(self, face, lattice):
        """Side-0 leaf holding each float lattice point, and its corner weights.

        Parameters
        ----------
        face : (k,) int64
        lattice : (k, 2) float64 — lattice coordinates on that face (see :class:`FaceGrid`)

        Returns
        -------
        element : (k,) int64 — side-0 element (−1 where none was found: off the face)
        weights : (k, 4) float64 — interpolation weights on the element's corners
        """
        grid = self.grid
        face = np.asarray(face, np.int64)
        x0 = np.asarray(lattice, np.float64)
        x = x0.copy()
        # Nudge towards the face's centre so points on edges fall inside one cell.
        S = grid.scale
        q = grid.is_quad[face]
        cx = np.where(q, grid.nu[face] * S / 2.0, grid.nu[face] * S / 3.0)
        cy = np.where(q, grid.nv[face] * S / 2.0, grid.nv[face] * S / 3.0)
        x[:, 0] += 1e-7 * (cx - x[:, 0])
        x[:, 1] += 1e-7 * (cy - x[:, 1])
        order, sorted_keys = self._leaf_index
        found = np.full(len(face), -1, np.int64)
        weights = np.zeros((len(face), 4))
        for level in range(int(self.leaves.level.max(initial=0)) + 1):
            todo = np.flatnonzero(found < 0)
            if len(todo) == 0:
                break
            s = S >> level
            fx, fy = x[todo, 0] / s, x[todo, 1] / s
            i, j = np.floor(fx).astype(np.int64), np.floor(fy).astype(np.int64)
            dn = (~q[todo]) & ((fx - i) + (fy - j) > 1.0)
            # Weights from the exact point (the nudge only picks the cell).
            du, dv = x0[todo, 0] / s - i, x0[todo, 1] / s - j
            key = _leaf_key(grid, face[todo], np.full(len(todo), level), i, j, dn)
            pos = np.minimum(np.searchsorted(sorted_keys, key), len(sorted_keys) - 1)
            hit = sorted_keys[pos] == key
            t = todo[hit]
            found[t] = order[pos[hit]]
            u, v, d, qq = du[hit], dv[hit], dn[hit], q[t]
            w = np.zeros((len(t), 4))
            k = np.flatnonzero(qq)                          # quads: bilinear
            w[k] = bilinear_weights(u[k], v[k])
            k = np.flatnonzero(~qq & ~d)                    # upright triangles
            w[k, 0], w[k, 1], w[k, 2] = 1 - u[k] - v[k], u[k], v[k]
            k = np.flatnonzero(~qq & d)                     # upside-down ones
            beta = 1 - u[k]
            alpha = v[k] - beta
            w[k, 0], w[k, 1], w[k, 2] = 1 - alpha - beta, alpha, beta
            weights[t] = w
        return found, weights

    def element_outline(self, elements):
        """Boundary loops of side-0 ``elements`` including T-vertices (finer neighbours' corners
        lying on their edges), so a mesh made of them has no cracks.

        Returns
        -------
        loop_vertex : (n,) int64 — side-0 receiver ids, loop after loop, counter-clockwise
        loop_total : (len(elements),) int64
        """
        elements = np.asarray(elements, np.int64)
        loops = [None] * len(elements)
        lv_all = self.leaves.take(elements)
        max_fine = int(self.leaves.level.max(initial=0))
        for level in np.unique(lv_all.level):
            sel = np.flatnonzero(lv_all.level == level)
            lv = lv_all.take(sel)
            lat = _leaf_lattice(self.grid, lv)
            nv = self.element_nverts[elements[sel]].astype(np.int64)
            # Candidate points at every finer dyadic step along each edge, in order.
            steps = 1 << max(0, max_fine - int(level))
            t = np.arange(1, steps)
            parts = []
            for k in range(4):
                a = lat[:, k]
                b = lat[np.arange(len(sel)), (k + 1) % nv]
                cand = a[:, None, :] * (steps - t)[None, :, None] + b[:, None, :] * t[None, :, None]
                exact = (cand % steps == 0).all(axis=2)
                cand = cand // steps
                key = _vertex_key(self.grid, np.repeat(lv.face[:, None], len(t), 1),
                                  cand[..., 0], cand[..., 1])
                pos = np.minimum(np.searchsorted(self.receiver_key, key), len(self.receiver_key) - 1)
                there = (self.receiver_key[pos] == key) & exact & (k < nv)[:, None]
                corner = np.where(k < nv, self.element_vertices[elements[sel], k], -1)
                parts.append(np.concatenate([corner[:, None], np.where(there, pos, -1)], axis=1))
            group = np.concatenate(parts, axis=1)
            for row, e in zip(group, sel):
                loops[e] = row[row >= 0]
        total = np.array([len(x) for x in loops], np.int64)
        flat = np.concatenate(loops) if loops else np.zeros(0, np.int64)
        return flat, total


def _quad_grid(corners, nu, nv):
    """Bilinear grid points of quads. corners (g, 4, 3) → (g, (nu+1)(nv+1), 3), u fastest."""
    u = np.linspace(0.0, 1.0, nu + 1)
    v = np.linspace(0.0, 1.0, nv + 1)
    uu, vv = np.meshgrid(u, v)
    uu = uu.ravel()[None, :, None]
    vv = vv.ravel()[None, :, None]
    c0, c1, c2, c3 = (corners[:, None, i] for i in range(4))
    return (1 - uu) * (1 - vv) * c0 + uu * (1 - vv) * c1 + uu * vv * c2 + (1 - uu) * vv * c3


def _quad_patch_polygons(corners, pu, pv):
    pts = _quad_grid(corners, pu, pv)
    i, j = np.meshgrid(np.arange(pu), np.arange(pv))
    i, j = i.ravel(), j.ravel()
    w = pu + 1
    cells = np.stack([j * w + i, j * w + i + 1, (j + 1) * w + i + 1, (j + 1) * w + i], axis=1)
    return pts[:, cells]                                       # (g, p, 4, 3)


def _tri_cells(n):
    """Cells (i, j, down) of an n-subdivided triangle, in a fixed order."""
    out = []
    for i in range(n):
        for j in range(n - i):
            out.append((i, j, 0))
            if i + j <= n - 2:
                out.append((i, j, 1))
    return np.array(out, np.int64).reshape(-1, 3)


def _tri_patch_polygons(corners, m):
    """Patch triangles of an m-subdivided triangle, in :func:`_tri_cells` order."""
    cells = _tri_cells(m)
    i, j, d = cells[:, 0], cells[:, 1], cells[:, 2]
    up = np.stack([np.stack([i, j], 1), np.stack([i + 1, j], 1), np.stack([i, j + 1], 1)], 1)
    dn = np.stack([np.stack([i + 1, j], 1), np.stack([i + 1, j + 1], 1), np.stack([i, j + 1], 1)], 1)
    ab = np.where(d[:, None, None] == 1, dn, up).astype(np.float64) / m   # (p, 3, 2)
    c0, c1, c2 = corners[:, None, None, 0], corners[:, None, None, 1], corners[:, None, None, 2]
    a = ab[None, ..., 0:1]
    b = ab[None, ..., 1:2]
    tri = c0 + a * (c1 - c0) + b * (c2 - c0)
    return np.concatenate([tri, tri[:, :, :1]], axis=2)


def _divisions(length, size):
    return np.maximum(1, np.ceil(length / size - 1e-9)).astype(np.int64)


def _base(scene, element_size, patch_size, depth):
    """The face grids, the patches and the level-0 leaves."""
    geo = scene.geometry
    corners = geo.corners()
    normals, face_area = geo.face_normals_and_areas()
    is_quad = geo.is_quad
    F = geo.n_faces
    e01 = np.linalg.norm(corners[:, 1] - corners[:, 0], axis=1)
    e12 = np.linalg.norm(corners[:, 2] - corners[:, 1], axis=1)
    e23 = np.linalg.norm(corners[:, 3] - corners[:, 2], axis=1)
    e30 = np.linalg.norm(corners[:, 0] - corners[:, 3], axis=1)
    e20 = np.linalg.norm(corners[:, 0] - corners[:, 2], axis=1)
    # A triangle's size: sqrt(2·area) (the half of a split quad subdivides like the quad), but at
    # least half its longest edge (slivers still split along their length).
    tri_size = np.maximum(np.sqrt(2 * face_area), 0.5 * np.maximum.reduce([e01, e12, e20]))
    len_u = np.where(is_quad, np.maximum(e01, e23), tri_size)
    len_v = np.where(is_quad, np.maximum(e12, e30), len_u)
    pu = _divisions(len_u, patch_size)
    pv = _divisions(len_v, patch_size)
    eu = _divisions(len_u / pu, element_size)
    ev = _divisions(len_v / pv, element_size)
    tri = ~is_quad
    pv[tri] = pu[tri]
    eu[tri] = np.maximum(eu[tri], ev[tri])
    ev[tri] = eu[tri]
    nu, nv = pu * eu, pv * ev
    n_patch = np.where(is_quad, pu * pv, pu * pu)
    patch_off = np.concatenate([[0], np.cumsum(n_patch)])
    patch_poly = np.zeros((patch_off[-1], 4, 3))
    parts = []
    keys = np.stack([is_quad.astype(np.int64), pu, pv, eu, ev], axis=1)
    uniq, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    for g, (quad, gpu, gpv, geu, gev) in enumerate(uniq):
        faces = np.flatnonzero(inverse == g)
        c = corners[faces]
        if quad:
            ppoly = _quad_patch_polygons(c, gpu, gpv)
            ii, jj = np.meshgrid(np.arange(gpu * geu), np.arange(gpv * gev))
            ii, jj = ii.ravel(), jj.ravel()
            dd = np.zeros(len(ii), np.int64)
            local_patch = (jj // gev) * gpu + ii // geu
        else:
            ppoly = _tri_patch_polygons(c, gpu)
            cells = _tri_cells(gpu * geu)
            ii, jj, dd = cells[:, 0], cells[:, 1], cells[:, 2]
            # The patch (a cell of the gpu-grid) holding each element's centroid.
            ca = np.where(dd == 1, ii + 2 / 3, ii + 1 / 3) / geu
            cb = np.where(dd == 1, jj + 2 / 3, jj + 1 / 3) / geu
            pi, pj = np.floor(ca).astype(np.int64), np.floor(cb).astype(np.int64)
            pdown = (ca - pi) + (cb - pj) > 1.0
            pcells = _tri_cells(gpu)
            lookup = {(a, b, d): k for k, (a, b, d) in enumerate(pcells.tolist())}
            local_patch = np.array([lookup[(a, b, int(d))] for a, b, d in zip(pi, pj, pdown)], np.int64)
        idx = patch_off[faces][:, None] + np.arange(ppoly.shape[1])[None, :]
        patch_poly[idx.ravel()] = ppoly.reshape(-1, 4, 3)
        m = len(ii)
        parts.append(Leaves(face=np.repeat(faces, m), level=np.zeros(len(faces) * m, np.int8),
                            i=np.tile(ii, len(faces)), j=np.tile(jj, len(faces)),
                            down=np.tile(dd.astype(bool), len(faces)),
                            patch=(patch_off[faces][:, None] + local_patch[None, :]).ravel()))
    leaves = Leaves.concat(parts) if parts else Leaves(*(np.zeros(0, t) for t in
                                                         (np.int64, np.int8, np.int64, np.int64, bool, np.int64)))
    leaves = leaves.take(np.argsort(leaves.face, kind="stable"))
    grid = FaceGrid(corners=corners, is_quad=is_quad, normal=normals, nu=nu, nv=nv, depth=depth,
                    patch_polygon=patch_poly, patch_face=np.repeat(np.arange(F), n_patch))
    return grid, leaves


def assemble(scene, grid, leaves, element_size, patch_size, tol=TOLERANCES):
    """A :class:`Hierarchy` from a face grid and quadtree leaves (both sides)."""
    geo = scene.geometry
    mats = scene.materials
    F = geo.n_faces
    is_quad = grid.is_quad
    normals = grid.normal
    lat = _leaf_lattice(grid, leaves)                                     # (E0, 4, 2)
    face_of = np.repeat(leaves.face[:, None], 4, axis=1)
    keys = _vertex_key(grid, face_of, lat[..., 0], lat[..., 1])
    r_key, rid = np.unique(keys, return_inverse=True)
    rid = rid.reshape(keys.shape)
    W = grid.width
    r_face = r_key // (W * W)
    r_A = (r_key // W) % W
    r_B = r_key % W
    r_pos = grid.lattice_to_world(r_face, r_A.astype(np.float64), r_B.astype(np.float64))
    n_recv = len(r_key)
    r_normal = normals[r_face]
    r_mat = geo.face_material[r_face]

    cell_quad = is_quad[leaves.face]
    elem_vertices = rid.copy()
    elem_vertices[~cell_quad, 3] = elem_vertices[~cell_quad, 0]
    cell_poly = r_pos[elem_vertices]
    _, cell_area = polygon_normals(cell_poly)
    nv = np.where(cell_quad, 4, 3)

    # Inset: towards the mean centroid of the elements around each receiver.
    cell_centroid = np.where(cell_quad[:, None], cell_poly.mean(axis=1), cell_poly[:, :3].mean(axis=1))
    cell_size = np.sqrt(cell_area)
    acc = np.zeros((n_recv, 3))
    acc_size = np.zeros(n_recv)
    cnt = np.zeros(n_recv)
    for k in range(4):
        use = k < nv
        r = elem_vertices[use, k]
        np.add.at(acc, r, cell_centroid[use])
        np.add.at(acc_size, r, cell_size[use])
        np.add.at(cnt, r, 1.0)
    cnt = np.maximum(cnt, 1)
    towards = acc / cnt[:, None] - r_pos
    dist = np.linalg.norm(towards, axis=1)
    local_size = acc_size / cnt
    # At least a few ray offsets: a ray leaves a receiver along its normal by the ray offset, and
    # on a face meeting another at an acute angle (a pyramid's inner side on the floor) a smaller
    # inset would put that origin inside the other face. Never more than a quarter of the way
    # to the elements' centre.
    def inset_by(fraction):
        inset = np.minimum(np.maximum(fraction * local_size,
                                      4.0 * tol.ray_offset * float(scene.diagonal)), 0.25 * dist)
        shift = np.where(dist > 1e-3 * local_size, inset / np.maximum(dist, 1e-300), 0.0)
        return r_pos + towards * shift[:, None]

    r_point = inset_by(tol.receiver_inset)
    r_gather = inset_by(tol.gather_inset)

    # Face corners on the lattice.
    S = grid.scale
    fA = np.stack([np.zeros(F, np.int64), grid.nu * S, np.where(is_quad, grid.nu * S, 0),
                   np.zeros(F, np.int64)], axis=1)
    fB = np.stack([np.zeros(F, np.int64), np.zeros(F, np.int64), grid.nv * S,
                   np.where(is_quad, grid.nv * S, -1)], axis=1)
    ck = _vertex_key(grid, np.repeat(np.arange(F)[:, None], 4, 1), fA, np.maximum(fB, 0))
    corner_recv = np.searchsorted(r_key, ck)
    corner_recv[:, 3] = np.where(is_quad, corner_recv[:, 3], -1)
    face_elements = np.searchsorted(leaves.face, np.arange(F + 1))

    patch_poly = grid.patch_polygon
    patch_face = grid.patch_face
    P0, R0 = len(patch_face), n_recv
    _, p_area = polygon_normals(patch_poly)
    p_normal = normals[patch_face]
    p_size = np.max(np.linalg.norm(patch_poly - np.roll(patch_poly, -1, axis=1), axis=2), axis=1)
    rho = mats.reflectance[geo.face_material]
    emis = mats.emission[geo.face_material]

    def both(a):
        return np.concatenate([a, a])

    back_poly = patch_poly[:, [0, 3, 2, 1]].copy()
    tri_p = ~is_quad[patch_face]
    back_poly[tri_p] = patch_poly[tri_p][:, [0, 2, 1, 0]]
    back_cells = elem_vertices[:, [0, 3, 2, 1]].copy()
    back_cells[~cell_quad] = elem_vertices[~cell_quad][:, [0, 2, 1, 0]]

    return with_textures(Hierarchy(
        patch_polygon=np.concatenate([patch_poly, back_poly]),
        patch_is_quad=both(is_quad[patch_face]),
        patch_normal=np.concatenate([p_normal, -p_normal]),
        patch_area=both(p_area),
        patch_size=both(p_size),
        patch_face=both(patch_face),
        patch_side=np.repeat(np.array([0, 1], np.int8), P0),
        patch_rho=both(rho[patch_face]),
        patch_emission=both(emis[patch_face]),
        element_vertices=np.concatenate([elem_vertices, back_cells + R0]),
        element_nverts=both(nv.astype(np.int8)),
        element_patch=np.concatenate([leaves.patch, leaves.patch + P0]),
        element_area=both(cell_area),
        element_face=both(leaves.face),
        element_level=both(leaves.level.astype(np.int8)),
        receiver_position=both(r_pos),
        receiver_point=both(r_point),
        receiver_gather_point=both(r_gather),
        receiver_normal=np.concatenate([r_normal, -r_normal]),
        receiver_rho=both(mats.reflectance[r_mat]),
        receiver_tau=both(mats.transmittance[r_mat]),
        receiver_emission=both(mats.emission[r_mat]),
        receiver_key=r_key,
        corner_receiver=np.stack([corner_recv, np.where(corner_recv >= 0, corner_recv + R0, -1)], axis=2),
        face_elements=face_elements,
        grid=grid,
        leaves=leaves,
        element_size=float(element_size),
        patch_size_target=float(patch_size),
        diagonal=float(scene.diagonal),
    ), scene)


def build_hierarchy(scene, element_size, patch_size, tol=TOLERANCES, depth=MAX_DEPTH):
    """Patches and level-0 elements of every face of ``scene``, both sides.

    Parameters
    ----------
    scene : Scene
    element_size, patch_size : float
        Largest element / patch edge in scene units.
    depth : int
        Deepest quadtree level later refinement may reach (at most :data:`MAX_DEPTH`).

    Returns
    -------
    Hierarchy
    """
    grid, leaves = _base(scene, element_size, patch_size, int(depth))
    return assemble(scene, grid, leaves, element_size, patch_size, tol)


def _children(grid, leaves):
    """The four children of each leaf, parent by parent."""
    q = grid.is_quad[leaves.face]
    i2, j2 = 2 * leaves.i, 2 * leaves.j
    # Quads: (2i, 2j), (2i+1, 2j), (2i+1, 2j+1), (2i, 2j+1).
    qi = np.stack([i2, i2 + 1, i2 + 1, i2], 1)
    qj = np.stack([j2, j2, j2 + 1, j2 + 1], 1)
    qd = np.zeros((len(leaves), 4), bool)
    # Upright triangle: three upright corners and the inverted middle.
    ui = np.stack([i2, i2 + 1, i2, i2], 1)
    uj = np.stack([j2, j2, j2 + 1, j2], 1)
    ud = np.array([[False, False, False, True]]).repeat(len(leaves), 0)
    # Inverted triangle: three inverted corners and the upright middle.
    di = np.stack([i2 + 1, i2 + 1, i2, i2 + 1], 1)
    dj = np.stack([j2, j2 + 1, j2 + 1, j2 + 1], 1)
    dd = np.array([[True, True, True, False]]).repeat(len(leaves), 0)
    down = leaves.down[:, None]
    ci = np.where(q[:, None], qi, np.where(down, di, ui))
    cj = np.where(q[:, None], qj, np.where(down, dj, uj))
    cd = np.where(q[:, None], qd, np.where(down, dd, ud))
    rep = lambda a: np.repeat(a, 4)
    return Leaves(face=rep(leaves.face), level=rep(leaves.level + 1).astype(np.int8), i=ci.ravel(),
                  j=cj.ravel(), down=cd.ravel(), patch=rep(leaves.patch))


@dataclass(frozen=True)
class Refinement:
    """What :func:`refine` changed.

    Attributes
    ----------
    hierarchy : Hierarchy — the refined hierarchy
    old_receiver : (R,) int64 — for each receiver of the new hierarchy, its id in the old one
        (−1 for a new receiver)
    new_receivers : (n,) int64 — ids (both sides) of the receivers that are new
    interp_receivers : (n, 4) int64, interp_weights : (n, 4) float64 — old receivers and weights
        that interpolate a value at each new receiver from the old elements
    """

    hierarchy: Hierarchy
    old_receiver: np.ndarray
    new_receivers: np.ndarray
    interp_receivers: np.ndarray
    interp_weights: np.ndarray


def refine(scene, h, split, tol=TOLERANCES):
    """Split the side-0 elements where ``split`` (E0,) is True (both sides alike) into 4.

    Elements already at the grid's depth are left as they are.
    """
    leaves = h.leaves
    split = np.asarray(split, bool) & (leaves.level < h.grid.depth)
    kept = leaves.take(np.flatnonzero(~split))
    kids = _children(h.grid, leaves.take(np.flatnonzero(split)))
    new_leaves = Leaves.concat([kept, kids])
    new_leaves = new_leaves.take(np.argsort(new_leaves.face, kind="stable"))
    nh = assemble(scene, h.grid, new_leaves, h.element_size, h.patch_size_target, tol)
    R0_old, R0 = len(h.receiver_key), len(nh.receiver_key)
    pos = np.minimum(np.searchsorted(h.receiver_key, nh.receiver_key), R0_old - 1)
    old0 = np.where(h.receiver_key[pos] == nh.receiver_key, pos, -1)
    new0 = np.flatnonzero(old0 < 0)
    # Interpolate each new receiver from the old leaf holding it.
    W = h.grid.width
    k = nh.receiver_key[new0]
    face = k // (W * W)
    lat = np.stack([(k // W) % W, k % W], axis=1).astype(np.float64)
    elem, wts = h.locate(face, lat)
    src = h.element_vertices[np.maximum(elem, 0)]
    wts = np.where((elem >= 0)[:, None], wts, 0.0)
    old = np.concatenate([old0, np.where(old0 >= 0, old0 + R0_old, -1)])
    return Refinement(hierarchy=nh, old_receiver=old,
                      new_receivers=np.concatenate([new0, new0 + R0]),
                      interp_receivers=np.concatenate([src, src + R0_old]),
                      interp_weights=np.concatenate([wts, wts]))


def with_materials(h, scene):
    """``h`` with the reflectance, transmittance and emission of ``scene``'s materials (the same
    faces as the scene ``h`` was built from: only colours may differ) — a relight's hierarchy."""
    geo, mats = scene.geometry, scene.materials
    W = h.grid.width
    r_mat = geo.face_material[h.receiver_key // (W * W)]
    p_mat = geo.face_material[h.patch_face]

    def both(a):
        return np.concatenate([a, a])

    return with_textures(replace(h, receiver_rho=both(mats.reflectance[r_mat]),
                                 receiver_tau=both(mats.transmittance[r_mat]),
                                 receiver_emission=both(mats.emission[r_mat]),
                                 patch_rho=mats.reflectance[p_mat],
                                 patch_emission=mats.emission[p_mat]), scene)
