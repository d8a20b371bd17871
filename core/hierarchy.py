"""Faces → patches (shooters) → elements (receivers), both sides of every face.

Every input face is split on a regular grid: quads bilinearly into ``Nu × Nv`` cells, triangles
barycentrically into ``N²`` triangles. Elements are the grid's cells; patches are blocks of
elements (the nested subdivisions coincide), so patches shoot and element vertices receive.
Each face has two sides (Cycles lights both sides of a surface independently): side 0 faces along
the face normal, side 1 against it, with its own patches, elements and receivers.

Receivers are the element grid vertices of each face (shared by that face's elements), inset a
hair into the face so that a vertex on a contact edge takes the limit from inside its face.
"""
from dataclasses import dataclass

import numpy as np

from .formfactor import polygon_normals
from .tolerances import TOLERANCES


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
    element_vertices : (E, 4) int64 — receiver ids; triangles repeat their first
    element_nverts : (E,) int8 — 3 or 4
    element_patch : (E,) int64
    element_area : (E,) float64
    element_face : (E,) int64
    receiver_position : (R, 3) float64 — on the surface (un-inset), for output meshes
    receiver_point : (R, 3) float64 — inset into its faces: where form factors are evaluated
    receiver_normal : (R, 3) float64 — unit, the side's normal
    receiver_rho : (R, 3) float64
    receiver_emission : (R, 3) float64
    corner_receiver : (F, 4, 2) int64 — receiver at each input face corner, per side; −1 pad
    face_elements : (F + 1,) int64 — CSR offsets: side-0 elements of face f are
        ``face_elements[f]:face_elements[f+1]`` (side 1: the same + E0)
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
    receiver_position: np.ndarray
    receiver_point: np.ndarray
    receiver_normal: np.ndarray
    receiver_rho: np.ndarray
    receiver_emission: np.ndarray
    corner_receiver: np.ndarray
    face_elements: np.ndarray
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


def _quad_grid(corners, nu, nv):
    """Bilinear grid points of quads. corners (g, 4, 3) → (g, (nu+1)(nv+1), 3), u fastest."""
    u = np.linspace(0.0, 1.0, nu + 1)
    v = np.linspace(0.0, 1.0, nv + 1)
    uu, vv = np.meshgrid(u, v)  # (nv+1, nu+1): row j, column i
    uu = uu.ravel()[None, :, None]
    vv = vv.ravel()[None, :, None]
    c0, c1, c2, c3 = (corners[:, None, i] for i in range(4))
    return (1 - uu) * (1 - vv) * c0 + uu * (1 - vv) * c1 + uu * vv * c2 + (1 - uu) * vv * c3


def _quad_cells(nu, nv, eu, ev):
    """Cells of a (nu × nv) grid: (cells, 4) local vertex ids and the patch of each cell."""
    i, j = np.meshgrid(np.arange(nu), np.arange(nv))
    i = i.ravel()
    j = j.ravel()
    w = nu + 1
    cells = np.stack([j * w + i, j * w + i + 1, (j + 1) * w + i + 1, (j + 1) * w + i], axis=1)
    patch = (j // ev) * (nu // eu) + (i // eu)
    return cells, patch


def _tri_grid(corners, n):
    """Barycentric grid points (i, j), i + j ≤ n, of triangles → (g, (n+1)(n+2)/2, 3)."""
    ii, jj = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    keep = (ii + jj) <= n
    a = (ii[keep] / n)[None, :, None]
    b = (jj[keep] / n)[None, :, None]
    c0, c1, c2 = corners[:, None, 0], corners[:, None, 1], corners[:, None, 2]
    return c0 + a * (c1 - c0) + b * (c2 - c0), ii[keep], jj[keep]


def _tri_cells(n, e):
    """Cells of an n-subdivided triangle: (n², 4) local ids (4th repeats 1st) and patch ids."""
    ii, jj = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    keep = (ii + jj) <= n
    lookup = -np.ones((n + 1, n + 1), np.int64)
    lookup[ii[keep], jj[keep]] = np.arange(keep.sum())
    cells, cent = [], []
    for i in range(n):
        for j in range(n - i):
            cells.append((lookup[i, j], lookup[i + 1, j], lookup[i, j + 1], lookup[i, j]))
            cent.append((i + 1 / 3, j + 1 / 3))
            if i + j <= n - 2:
                cells.append((lookup[i + 1, j], lookup[i + 1, j + 1], lookup[i, j + 1],
                              lookup[i + 1, j]))
                cent.append((i + 2 / 3, j + 2 / 3))
    cells = np.array(cells, np.int64)
    cent = np.array(cent) / e
    pi = np.floor(cent[:, 0]).astype(np.int64)
    pj = np.floor(cent[:, 1]).astype(np.int64)
    down = (cent[:, 0] - pi) + (cent[:, 1] - pj) > 1.0
    m = n // e
    code = (pi * m + pj) * 2 + down
    _, patch = np.unique(code, return_inverse=True)
    return cells, patch.ravel()


def _tri_patch_polygons(corners, m):
    """Patch triangles of an m-subdivided triangle in the order of :func:`_tri_cells` codes."""
    polys = []
    for pi in range(m):
        for pj in range(m - pi):
            polys.append(((pi, pj), (pi + 1, pj), (pi, pj + 1)))          # up, code even
            if pi + pj <= m - 2:
                polys.append(((pi + 1, pj), (pi + 1, pj + 1), (pi, pj + 1)))  # down, odd
    # Sort like np.unique on codes: (pi*m + pj)*2 + down
    codes = []
    for pi in range(m):
        for pj in range(m - pi):
            codes.append((pi * m + pj) * 2)
            if pi + pj <= m - 2:
                codes.append((pi * m + pj) * 2 + 1)
    order = np.argsort(codes)
    ab = np.array(polys, np.float64)[order] / m            # (p, 3, 2)
    c0, c1, c2 = corners[:, None, None, 0], corners[:, None, None, 1], corners[:, None, None, 2]
    a = ab[None, ..., 0:1]
    b = ab[None, ..., 1:2]
    tri = c0 + a * (c1 - c0) + b * (c2 - c0)                # (g, p, 3, 3)
    return np.concatenate([tri, tri[:, :, :1]], axis=2)     # repeat first vertex


def _divisions(length, size):
    return np.maximum(1, np.ceil(length / size - 1e-9)).astype(np.int64)


def build_hierarchy(scene, element_size, patch_size, tol=TOLERANCES, face_refine=None):
    """Subdivide every face of ``scene`` into patches and elements, both sides.

    Parameters
    ----------
    scene : Scene
    element_size, patch_size : float
        Largest element / patch edge in scene units.
    face_refine : (F,) int or None
        Per face, how many times its elements are halved again (adaptive refinement where the
        direct light changes fast: a shadow edge crossing the face).

    Returns
    -------
    Hierarchy
    """
    geo = scene.geometry
    mats = scene.materials
    corners = geo.corners()
    normals, _ = geo.face_normals_and_areas()
    n_faces = geo.n_faces
    is_quad = geo.is_quad
    diag = scene.diagonal

    # Divisions per face.
    e01 = np.linalg.norm(corners[:, 1] - corners[:, 0], axis=1)
    e12 = np.linalg.norm(corners[:, 2] - corners[:, 1], axis=1)
    e23 = np.linalg.norm(corners[:, 3] - corners[:, 2], axis=1)
    e30 = np.linalg.norm(corners[:, 0] - corners[:, 3], axis=1)
    e20 = np.linalg.norm(corners[:, 0] - corners[:, 2], axis=1)
    # A triangle's size: sqrt(2·area) (a right triangle's leg; the half of a split quad subdivides
    # like the quad), but at least half its longest edge (slivers still split along their length).
    _, face_area = geo.face_normals_and_areas()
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
    if face_refine is not None:
        scale = 2 ** np.asarray(face_refine, np.int64)
        eu = eu * scale
        ev = ev * scale

    # Per-group vectorised subdivision; collect per face in face order.
    face_points = [None] * n_faces       # grid points
    face_cells = [None] * n_faces        # (cells, 4) local ids
    face_cell_patch = [None] * n_faces
    face_patch_poly = [None] * n_faces   # (p, 4, 3)
    face_corner_local = [None] * n_faces
    keys = np.stack([is_quad.astype(np.int64), pu, pv, eu, ev], axis=1)
    uniq, inverse = np.unique(keys, axis=0, return_inverse=True)
    for g, (quad, gpu, gpv, geu, gev) in enumerate(uniq):
        faces = np.flatnonzero(inverse.ravel() == g)
        c = corners[faces]
        if quad:
            nu, nv = gpu * geu, gpv * gev
            pts = _quad_grid(c, nu, nv)
            cells, cpatch = _quad_cells(nu, nv, geu, gev)
            ppoly = _quad_grid(c, gpu, gpv)
            pcells, _ = _quad_cells(gpu, gpv, 1, 1)
            ppoly = ppoly[:, pcells]                                   # (g, p, 4, 3)
            w = nu + 1
            corner_local = np.array([0, nu, nv * w + nu, nv * w])
        else:
            n = gpu * geu
            pts, _, _ = _tri_grid(c, n)
            cells, cpatch = _tri_cells(n, geu)
            ppoly = _tri_patch_polygons(c, gpu)
            ii, jj = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
            keep = (ii + jj) <= n
            lookup = -np.ones((n + 1, n + 1), np.int64)
            lookup[ii[keep], jj[keep]] = np.arange(keep.sum())
            corner_local = np.array([lookup[0, 0], lookup[n, 0], lookup[0, n], -1])
        for k, f in enumerate(faces):
            face_points[f] = pts[k]
            face_cells[f] = cells
            face_cell_patch[f] = cpatch
            face_patch_poly[f] = ppoly[k]
            face_corner_local[f] = corner_local

    # Flatten (side 0).
    n_pts = np.array([len(p) for p in face_points], np.int64)
    n_cells = np.array([len(c) for c in face_cells], np.int64)
    n_pp = np.array([len(p) for p in face_patch_poly], np.int64)
    pt_off = np.concatenate([[0], np.cumsum(n_pts)])
    cell_off = np.concatenate([[0], np.cumsum(n_cells)])
    pp_off = np.concatenate([[0], np.cumsum(n_pp)])
    points = np.concatenate(face_points)
    point_face = np.repeat(np.arange(n_faces), n_pts)
    cells = np.concatenate([fc + pt_off[f] for f, fc in enumerate(face_cells)])
    cell_patch = np.concatenate([cp + pp_off[f] for f, cp in enumerate(face_cell_patch)])
    cell_face = np.repeat(np.arange(n_faces), n_cells)
    patch_poly = np.concatenate(face_patch_poly)
    patch_face = np.repeat(np.arange(n_faces), n_pp)
    corner_pt = np.stack([np.where(face_corner_local[f] >= 0, face_corner_local[f] + pt_off[f], -1)
                          for f in range(n_faces)])

    cell_quad = is_quad[cell_face]
    cell_poly = points[cells]
    _, cell_area = polygon_normals(cell_poly)
    p_normal, p_area = polygon_normals(patch_poly)
    # Use the face's normal (consistent across its patches, robust for slivers).
    p_normal = normals[patch_face]
    p_size = np.max(np.linalg.norm(patch_poly - np.roll(patch_poly, -1, axis=1), axis=2), axis=1)

    # Receivers are the grid points of each face: shared by the elements of that face, not across
    # faces, so that every face corner takes the limit from inside its own face — a vertex on a
    # contact line (a block standing on the floor) is lit on one side of the line and dark on
    # the other, exactly as Cycles bakes each corner from inside its triangle.
    q = max(diag * 1e-9, 1e-300)
    mat_of_point = geo.face_material[point_face]
    key = np.concatenate([np.round(points / q).astype(np.int64),
                          point_face[:, None].astype(np.int64)], axis=1)
    uniq_key, first, rid = np.unique(key, axis=0, return_index=True, return_inverse=True)
    rid = rid.ravel()
    n_recv = len(first)
    r_pos = points[first]
    r_normal = normals[point_face[first]]
    r_mat = mat_of_point[first]

    # Inset: towards the mean centroid of the elements around each receiver.
    cell_centroid = cell_poly[:, :4].mean(axis=1)
    cell_centroid = np.where(cell_quad[:, None], cell_centroid, cell_poly[:, :3].mean(axis=1))
    cell_size = np.sqrt(cell_area)
    nv = np.where(cell_quad, 4, 3)
    acc = np.zeros((n_recv, 3))
    acc_size = np.zeros(n_recv)
    cnt = np.zeros(n_recv)
    for k in range(4):
        use = k < nv
        r = rid[cells[use, k]]
        np.add.at(acc, r, cell_centroid[use])
        np.add.at(acc_size, r, cell_size[use])
        np.add.at(cnt, r, 1.0)
    cnt = np.maximum(cnt, 1)
    towards = acc / cnt[:, None] - r_pos
    dist = np.linalg.norm(towards, axis=1)
    local_size = acc_size / cnt
    shift = np.where(dist > 1e-3 * local_size, tol.receiver_inset * local_size / np.maximum(dist, 1e-300), 0.0)
    r_point = r_pos + towards * shift[:, None]

    elem_vertices = rid[cells]
    elem_vertices[~cell_quad, 3] = elem_vertices[~cell_quad, 0]
    corner_recv = np.where(corner_pt >= 0, rid[np.maximum(corner_pt, 0)], -1)

    P0, E0, R0 = len(patch_face), len(cell_face), n_recv
    rho = mats.reflectance[geo.face_material]
    emis = mats.emission[geo.face_material]

    def both(a):
        return np.concatenate([a, a])

    back_poly = patch_poly[:, [0, 3, 2, 1]].copy()
    tri_p = ~is_quad[patch_face]
    back_poly[tri_p] = patch_poly[tri_p][:, [0, 2, 1, 0]]
    back_cells = elem_vertices[:, [0, 3, 2, 1]].copy()
    back_cells[~cell_quad] = elem_vertices[~cell_quad][:, [0, 2, 1, 0]]

    return Hierarchy(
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
        element_patch=np.concatenate([cell_patch, cell_patch + P0]),
        element_area=both(cell_area),
        element_face=both(cell_face),
        receiver_position=both(r_pos),
        receiver_point=both(r_point),
        receiver_normal=np.concatenate([r_normal, -r_normal]),
        receiver_rho=both(mats.reflectance[r_mat]),
        receiver_emission=both(mats.emission[r_mat]),
        corner_receiver=np.stack([corner_recv, np.where(corner_recv >= 0, corner_recv + R0, -1)], axis=2),
        face_elements=cell_off,
        element_size=float(element_size),
        patch_size_target=float(patch_size),
        diagonal=float(diag),
    )
