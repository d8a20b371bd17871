"""Outlines of nearby parallel faces cut into the faces behind them, so trapped light stays put.

An Emission shader lights both sides of a lamp, so a luminaire's panel lights the inside of its
housing, and a panel hung in front of a wall lights the wall behind it. In Cycles that light stays
where it is (between the panel and the wall, inside the housing) but an element of the wall or the
ceiling that reaches both under the lamp and beside it averages the trapped light with the room's
and sends it into the room (a flush ceiling box: the whole room 13 % too bright). Subdividing the
element only narrows the straddling strip. Cutting the face along the lamp's outline removes it:
no element then lies on both sides of the outline, and visibility alone decides what leaves.

Two parallel faces that overlap seen along the normal are cut into each other when they are
coplanar facing away from each other (a box's top flush with the ceiling, a rug on a floor: the
overlap then stays in the smaller object's face alone), or when one of them emits and they lie
closer than both an element and :data:`GAP_RATIO` × the smaller face (a panel a millimetre or a
centimetre in front of a wall: rings past the panel's rim hold the light that spills from the
gap). The pieces of a face are convex quads and triangles; every piece remembers its face, so
results go back onto the input mesh (:class:`Imprinted`). How and why, with figures:
docs/engine.md, "Trapped light".
"""
from dataclasses import dataclass, replace

import numpy as np

from .raycast import RayCaster
from .scene import Geometry, Scene
from .tolerances import TOLERANCES

#: Faces closer than this share of the smaller one's size (√area) are cut into each other. Why:
#: light trapped in a gap g fades within a few g of its rim, so beyond a quarter of the face the
#: gap is open and ordinary subdivision follows the light.
GAP_RATIO = 0.25
#: Faces whose normals agree within this (|cos|) count as parallel (about 1.5°).
PARALLEL = 0.99965
#: Faces smaller than this share of the element size do not probe for neighbours. Why: a dense
#: mesh's tiny triangles are each inside one element anyway; probing them costs rays, not light.
MIN_PROBE = 1.0 / 16.0
#: Rings past a free edge of a face held apart by a gap g: at g, RING_STEP·g, … (at most RINGS,
#: none as wide as half an element). Why: see :func:`_outlines`; at s = g the glow has fallen
#: to 0.15 of the rim's, at 4g to 0.015, at 16g to 0.001, and each ring's two rows of corners
#: then hold its mean within a few per cent of the glow at the rim.
RINGS = 4
RING_STEP = 4.0
#: A cut that would leave a piece smaller than this share of the face is not made. Why: slivers
#: cost elements and receivers and hold no light worth separating.
MIN_PIECE = 1e-4


@dataclass(frozen=True)
class Imprinted:
    """A scene whose faces are cut along the outlines of the faces pressed against them.

    Attributes
    ----------
    scene : Scene — the faces as pieces (a face that was not cut is its own single piece)
    parent : (F', ) int64 — the input face of each piece, non-decreasing
    start : (F + 1,) int64 — CSR offsets: the pieces of input face f are ``start[f]:start[f+1]``
    hidden : (F',) bool — pieces inside the outline of a coplanar face (a housing's top against
        the ceiling): nobody can see them
    corner_piece, corner_slot : (F, 4) int64 — for each input face corner, the visible piece
        and its corner that show it (−1 in a triangle's padding, and where no visible piece
        holds the corner: it lies under a face pressed against it, and shows 0)
    """

    scene: Scene
    parent: np.ndarray
    start: np.ndarray
    hidden: np.ndarray
    corner_piece: np.ndarray
    corner_slot: np.ndarray

    @property
    def n_cut(self) -> int:
        """Input faces that were cut into more than one piece."""
        return int((np.diff(self.start) > 1).sum())

    @property
    def hidden_face(self):
        """(F,) bool: input faces all of whose pieces are hidden."""
        count = np.diff(self.start)
        return np.bincount(self.parent, self.hidden, minlength=len(count)) == count

    def corner_receiver(self, h):
        """(F, 4, 2) int64: the receiver showing each input face corner on each side, from the
        hierarchy ``h`` built on :attr:`scene` (−1 in a triangle's padding)."""
        cr = h.corner_receiver[np.maximum(self.corner_piece, 0), np.maximum(self.corner_slot, 0)]
        return np.where((self.corner_piece >= 0)[..., None], cr, -1)

    def piece_at(self, face, points, h):
        """(k,) int64: the piece of input ``face`` (k,) holding each world point (k, 3); the
        face's first piece where none does (a point off the face), −1 for a face with no piece
        left (it lay wholly against a smaller object's face, which took its place)."""
        face = np.asarray(face, np.int64)
        count = self.start[face + 1] - self.start[face]
        out = np.where(count > 0, self.start[face], -1)
        todo = np.flatnonzero(count > 1)
        for rank in range(int(count.max(initial=1))):
            if not len(todo):
                break
            piece = self.start[face[todo]] + rank
            elem, _ = h.locate_points(piece, points[todo])
            found = elem >= 0
            out[todo[found]] = piece[found]
            todo = todo[~found & (rank + 1 < count[todo])]
        return out


def identity(scene: Scene) -> Imprinted:
    """Every face its own piece (nothing pressed against anything)."""
    F = scene.geometry.n_faces
    nv = np.where(scene.geometry.faces[:, 3] >= 0, 4, 3)
    slot = np.where(np.arange(4)[None, :] < nv[:, None], np.arange(4)[None, :], -1)
    piece = np.where(slot >= 0, np.arange(F)[:, None], -1)
    return Imprinted(scene, np.arange(F), np.arange(F + 1), np.zeros(F, bool), piece, slot)


def imprint(scene: Scene, element_size: float, tol=TOLERANCES, threads=0) -> Imprinted:
    """Cut every face along the outlines of the parallel faces pressed against it (see module)."""
    emits = scene.materials.emission[scene.geometry.face_material].max(axis=1) > 0
    pairs = _pressed_pairs(scene.geometry, scene.diagonal, element_size, tol, threads, emits)
    if not len(pairs):
        return identity(scene)
    return _cut(scene, pairs, element_size, tol)


@dataclass(frozen=True)
class Pressed:
    """Pairs of parallel faces closer than the gap rule, each unordered pair once.

    a, b : (p,) int64 — the faces (a < b)
    coplanar : (p,) bool — they lie in one plane (a housing's top on the ceiling)
    gap : (p,) float64 — the narrowest gap the probes measured (0 where coplanar)
    """

    a: np.ndarray
    b: np.ndarray
    coplanar: np.ndarray
    gap: np.ndarray

    @staticmethod
    def none() -> "Pressed":
        return Pressed(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, bool),
                       np.zeros(0))

    def __len__(self) -> int:
        return len(self.a)


def _pressed_pairs(geo, diagonal, element_size, tol, threads, emits):
    """The :class:`Pressed` pairs, found by short rays along the normal from points of each
    face."""
    F = geo.n_faces
    normal, area = geo.face_normals_and_areas()
    size = np.sqrt(area)
    c = geo.corners()
    nv = np.where(geo.faces[:, 3] >= 0, 4, 3)
    centre = np.where((nv == 4)[:, None], c.mean(axis=1), c[:, :3].mean(axis=1))
    # A canonical normal per face (its largest component positive): parallel faces facing
    # opposite ways fall in different classes, so a probe into the other class never meets
    # the face it starts on, even where the two are coplanar.
    axis = np.argmax(np.abs(normal), axis=1)
    sign = np.sign(normal[np.arange(F), axis])
    sign[sign == 0] = 1.0
    m = normal * sign[:, None]
    probe = np.flatnonzero((area > 0) & (size >= MIN_PROBE * element_size))
    if not len(probe):
        return Pressed.none()
    # Probe points: the centre, halfway to each corner and close to each corner.
    pts = [centre[probe]]
    for frac in (0.5, 0.95):
        for k in range(4):
            pts.append(centre[probe] + frac * (c[probe, k] - centre[probe]))
    pts = np.stack(pts, axis=1)                                     # (n, 9, 3)
    src = np.repeat(probe, pts.shape[1])
    pts = pts.reshape(-1, 3)
    up = np.repeat(m[probe], 9, axis=0)
    delta = tol.ray_offset * diagonal
    tris = np.concatenate([c[:, [0, 1, 2]], c[nv == 4][:, [0, 2, 3]]])
    tri_face = np.concatenate([np.arange(F), np.flatnonzero(nv == 4)])
    casters = {}
    try:
        for cls in (1.0, -1.0):
            in_cls = sign[tri_face] == cls
            if in_cls.any():
                casters[cls] = (RayCaster(tris[in_cls], threads), tri_face[in_cls])
        found = []
        for direction in (1.0, -1.0):
            # Per probe, the nearest face past its own plane along ``direction``, in either
            # class: a face with another between (a housing's top between the ceiling and the
            # panel under it) is not pressed against it.
            near_gap = np.full(len(pts), np.inf)
            near_face = np.full(len(pts), -1)
            near_cop = np.zeros(len(pts), bool)
            for cls, (caster, faces_cls) in casters.items():
                same = sign[src] == cls
                # Into the other class: start on the near side of the own plane and cross it
                # (a coplanar face there is met at t = delta); into the own class: start on the
                # far side, so the own plane (and its coplanar neighbours) lies behind.
                start = np.where(same, direction, -direction)[:, None] * delta
                prim, t = caster.intersect(pts + up * start, up * direction)
                coplanar = ~same & (prim >= 0) & (np.abs(t - delta) <= delta)
                gap = np.where(same, t + delta, t - delta)
                better = (prim >= 0) & (coplanar | (gap > 0)) & (gap < near_gap)
                near_gap[better] = np.where(coplanar, 0.0, gap)[better]
                near_face[better] = faces_cls[prim[better]]
                near_cop[better] = coplanar[better]
            hit = near_face >= 0
            a, b, cop, gap = src[hit], near_face[hit], near_cop[hit], near_gap[hit]
            # A gap both faces see only with their backs is the inside of a closed object (a
            # table top over its underside): nothing is trapped there.
            toward = direction * sign[a]                # > 0: b lies in front of a
            b_faces_a = -toward * np.einsum("ij,ij->i", normal[a], normal[b]) > 0
            inside = (toward < 0) & ~b_faces_a & ~cop
            found.append((a[~inside], b[~inside], cop[~inside], gap[~inside]))
    finally:
        for caster, _ in casters.values():
            caster.close()
    a, b, coplanar, gap = (np.concatenate(x) for x in zip(*found))
    return _keep_pressed(a, b, coplanar, gap, normal, size, element_size, emits)


def _keep_pressed(a, b, coplanar, gap, normal, size, element_size, emits):
    """The probe hits (probing face, face hit, coplanar, gap) that satisfy the gap rule, as
    unique unordered (A, B, coplanar) rows. A gap counts only with an emitter on one side:
    light is trapped where a lamp's back shines; a dark slot (the ceiling over a housing 1 cm
    under it) takes the room's light at its rims, which subdivision there already follows."""
    parallel = np.abs(np.einsum("ij,ij->i", normal[a], normal[b])) >= PARALLEL
    limit = np.minimum(element_size, GAP_RATIO * np.minimum(size[a], size[b]))
    keep = (a != b) & parallel & (coplanar | ((gap <= limit) & (emits[a] | emits[b])))
    lo, hi = np.minimum(a, b)[keep], np.maximum(a, b)[keep]
    cop = coplanar[keep]
    if not len(lo):
        return Pressed.none()
    key = np.stack([lo, hi], 1)
    uniq, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.ravel()
    flat = np.zeros(len(uniq), bool)
    np.logical_or.at(flat, inv, cop)
    nearest = np.full(len(uniq), np.inf)
    np.minimum.at(nearest, inv, np.where(cop, 0.0, gap[keep]))
    return Pressed(uniq[:, 0], uniq[:, 1], flat, nearest)


#: States of a part of a face while it is cut (see :func:`_cut`).
VISIBLE, HIDDEN, DROPPED = 0, 1, 2


# --- cutting, in each face's plane -----------------------------------------------------------
# A polygon vertex is a row [x, y, X, Y, Z, U, V, corner]: its coordinates in the face's plane,
# its world position, its UV, and the face corner it is (−1 for a vertex a cut made).

def _frame(corners):
    """(origin, t1, t2) of a face's plane: t1 along its first edge, t2 = n × t1."""
    o = corners[0]
    n = np.cross(corners[1] - corners[0], corners[2] - corners[0])
    if len(corners) == 4:
        n = n + np.cross(corners[2] - corners[0], corners[3] - corners[0])
    n = n / np.linalg.norm(n)
    t1 = corners[1] - corners[0]
    t1 = t1 / np.linalg.norm(t1)
    return o, t1, np.cross(n, t1)


def _area(poly):
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x[:-1], y[1:]) - np.dot(y[:-1], x[1:]) + x[-1] * y[0] - y[-1] * x[0])


def _clip(poly, a, b):
    """The part of convex ``poly`` left of the directed line a → b (Sutherland–Hodgman)."""
    if not len(poly):
        return poly
    d = (b[0] - a[0]) * (poly[:, 1] - a[1]) - (b[1] - a[1]) * (poly[:, 0] - a[0])
    out = []
    n = len(poly)
    for i in range(n):
        j = (i + 1) % n
        if d[i] >= 0:
            out.append(poly[i])
        if (d[i] >= 0) != (d[j] >= 0):
            s = d[i] / (d[i] - d[j])
            v = poly[i] + s * (poly[j] - poly[i])
            v[7] = -1.0
            out.append(v)
    return _tidy(np.array(out)) if out else poly[:0]


def _tidy(poly):
    """``poly`` without repeated and collinear vertices (a cut through a corner leaves both)."""
    if len(poly) < 3:
        return poly[:0]
    xy = poly[:, :2]
    scale = max(float((xy.max(axis=0) - xy.min(axis=0)).max()), 1e-300)
    changed = True
    while changed and len(poly) >= 3:
        changed = False
        n = len(poly)
        prev, nxt = poly[np.arange(-1, n - 1)], poly[np.arange(1, n + 1) % n]
        cross = ((poly[:, 0] - prev[:, 0]) * (nxt[:, 1] - prev[:, 1])
                 - (poly[:, 1] - prev[:, 1]) * (nxt[:, 0] - prev[:, 0]))
        # Only vertices a cut made go: an input corner must stay, it carries its colour back.
        flat = (np.abs(cross) <= 1e-12 * scale * scale) & (poly[:, 7] < 0)
        if flat.any():
            poly = np.delete(poly, int(np.argmax(flat)), axis=0)
            changed = True
    return poly if len(poly) >= 3 else poly[:0]


def _split(piece, outline, min_area):
    """``piece`` cut by the convex CCW ``outline`` (k, 2) → (outside pieces, inside or None).
    None inside: no cut (no overlap, or only slivers would result)."""
    # Most calls decide at once: every vertex on the inner side of every edge (wholly inside),
    # or all on the outer side of one edge (no overlap).
    a, b = outline, np.roll(outline, -1, axis=0)
    d = ((b[:, None, 0] - a[:, None, 0]) * (piece[None, :, 1] - a[:, None, 1])
         - (b[:, None, 1] - a[:, None, 1]) * (piece[None, :, 0] - a[:, None, 0]))  # (k, n)
    if (d >= 0).all():
        return [], piece
    if (d <= 0).all(axis=1).any():
        return [], None
    inside, outs = piece, []
    k = len(outline)
    for i in range(k):
        a, b = outline[i], outline[(i + 1) % k]
        out = _clip(inside, b, a)
        if len(out) and _area(out) >= min_area:
            outs.append(out)
            inside = _clip(inside, a, b)
            if not len(inside) or _area(inside) < min_area:
                return [], None
    if not outs:
        return [], inside          # wholly inside the outline
    return outs, inside


def _convex(corners2d):
    """Whether a polygon (k, 2) is convex (either winding)."""
    e = np.roll(corners2d, -1, axis=0) - corners2d
    nxt = np.roll(e, -1, axis=0)
    cross = e[:, 0] * nxt[:, 1] - e[:, 1] * nxt[:, 0]
    return bool((cross > 0).all() or (cross < 0).all())


def _offset(outline, push):
    """Convex CCW ``outline`` (k, 2) with each edge i moved outwards by ``push[i]``."""
    e = np.roll(outline, -1, axis=0) - outline
    n = np.column_stack([e[:, 1], -e[:, 0]]) / np.linalg.norm(e, axis=1)[:, None]
    d = np.einsum("ij,ij->i", n, outline) + push              # edge i: n_i · p = d_i
    out = np.empty_like(outline)
    for i in range(len(outline)):
        j = i - 1                                              # vertex i joins edges i-1, i
        m = np.array([n[j], n[i]])
        out[i] = np.linalg.solve(m, [d[j], d[i]])
    return out


def _outlines(corners2d, free, gap, element_size):
    """The outlines that cut a face seen in another's plane, largest first.

    Where the two are apart (``gap`` > 0), light from the gap spills a few gaps past the face's
    free edges (a lamp's back, glowing on the wall around it: the view factor of the lamp's back
    from a point ``s`` beyond its rim is ½(1 − s/√(s² + g²))). Rings at g, 4g, 16g, … past each
    free edge hold that glow in strips as narrow as it is, so no element beside the lamp takes
    the rim's light at its corner and spreads it over its width. ``free`` (k,) bool: edges not
    continued by a coplanar neighbour (a wall tile's edges are not a rim). The same rings inside
    the rim hold what the room sees of the gap through its slit."""
    if len(corners2d) == 4 and not _convex(corners2d):
        return [q[::-1] if _area(_rows(q)) < 0 else q
                for q in (corners2d[[0, 1, 2]], corners2d[[0, 2, 3]])]
    if _area(_rows(corners2d)) < 0:
        corners2d, free = corners2d[::-1], np.roll(free[::-1], -1)
    if gap <= 0 or not free.any():
        return [corners2d]
    outer, inner = [], []
    perimeter = np.linalg.norm(np.roll(corners2d, -1, axis=0) - corners2d, axis=1).sum()
    deepest = _area(_rows(corners2d)) / perimeter          # a quarter of a square's side
    width = gap
    for _ in range(RINGS):
        if width >= 0.5 * element_size:
            break
        outer.append(_offset(corners2d, np.where(free, width, 0.0)))
        if width < deepest:
            inner.append(_offset(corners2d, np.where(free, -width, 0.0)))
        width *= RING_STEP
    return outer[::-1] + [corners2d] + inner


def _rows(corners2d):
    """Polygon rows (see above) holding only plane coordinates, for :func:`_area`."""
    return np.column_stack([corners2d, np.zeros((len(corners2d), 6))])


def _free_edges(geo, normal, diagonal, tol, faces):
    """(F, 4) bool, filled for ``faces`` (k,) only: edge k (corner k → k + 1) of the face is not
    shared with a parallel face of the same orientation (False past a triangle's third edge)."""
    F = geo.n_faces
    free = np.zeros((F, 4), bool)
    if not len(faces):
        return free
    nv = np.where(geo.faces[:, 3] >= 0, 4, 3)
    q = np.round(geo.corners() / (tol.coincident_corner * diagonal)).astype(np.int64)
    k = np.arange(4)
    nxt = np.where(k[None, :] + 1 < nv[:, None], k[None, :] + 1, 0)
    a = q.reshape(-1, 3)
    b = np.take_along_axis(q, nxt[..., None].repeat(3, 2), axis=1).reshape(-1, 3)
    swap = _lex_greater(a, b)
    key = np.concatenate([np.where(swap[:, None], b, a), np.where(swap[:, None], a, b)], axis=1)
    valid = (k[None, :] < nv[:, None]).ravel()
    # Only edges that might be the asked faces' partners: the same hash (a collision merely
    # costs a ring).
    h = (key * np.array([1, 31, 961, 29791, 923521, 28629151], np.int64)).sum(axis=1)
    mine = np.zeros(F * 4, bool)
    mine[(np.asarray(faces)[:, None] * 4 + k[None, :]).ravel()] = True
    mine &= valid
    idx = np.flatnonzero(valid & np.isin(h, h[mine]))
    face = idx // 4
    _, inv, counts = np.unique(key[idx], axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    order = np.argsort(inv, kind="stable")
    first = np.concatenate([[0], np.cumsum(counts)])[:-1]
    shared = np.zeros(len(idx), bool)
    for gi in np.flatnonzero(counts > 1):
        members = order[first[gi]:first[gi] + counts[gi]]
        fn = normal[face[members]]
        together = (fn @ fn.T) > PARALLEL
        np.fill_diagonal(together, False)
        shared[members[together.any(axis=1)]] = True
    flat = free.reshape(-1)
    flat[idx] = ~shared
    flat &= mine
    return free


def _lex_greater(x, y):
    """(n,) bool: row x[i] > y[i] lexicographically (both (n, 3) int64)."""
    out = np.zeros(len(x), bool)
    decided = np.zeros(len(x), bool)
    for j in range(x.shape[1]):
        gt, lt = x[:, j] > y[:, j], x[:, j] < y[:, j]
        out |= ~decided & gt
        decided |= gt | lt
    return out


def _centre_inside(poly, outlines):
    """Whether the centroid of ``poly`` lies inside one of the convex ``outlines``."""
    x = poly[:, :2].mean(axis=0)
    for outline in outlines:
        for q in _outlines(outline, np.zeros(len(outline), bool), 0.0, 1.0):
            a, b = q, np.roll(q, -1, axis=0)
            if (((b[:, 0] - a[:, 0]) * (x[1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (x[0] - a[:, 0]))
                    >= 0).all():
                return True
    return False


def _polygons(poly):
    """A convex polygon (n ≥ 3 rows) as quads and a triangle: a fan of quads from vertex 0."""
    n = len(poly)
    out, i = [], 1
    while i + 2 < n:
        out.append(poly[[0, i, i + 1, i + 2]])
        i += 2
    if i + 1 < n:
        out.append(poly[[0, i, i + 1]])
    return out


def _cut(scene, pairs, element_size, tol):
    geo = scene.geometry
    F = geo.n_faces
    c = geo.corners()
    nv = np.where(geo.faces[:, 3] >= 0, 4, 3)
    uv = geo.face_uv if geo.face_uv is not None else np.zeros((F, 4, 2))
    normal, area = geo.face_normals_and_areas()
    emits = scene.materials.emission[geo.face_material].max(axis=1) > 0
    coverers = np.unique(np.concatenate([pairs.a, pairs.b]))
    free = _free_edges(geo, normal, scene.diagonal, tol, coverers)
    # Smaller objects first (then smaller faces): where two coplanar faces overlap, the first keeps it.
    object_area = np.bincount(geo.face_object, area, minlength=len(geo.object_names))
    rank = np.empty(F, np.int64)
    rank[np.lexsort((np.arange(F), area, object_area[geo.face_object]))] = np.arange(F)
    # Who presses on whom: both ways.
    against = {}
    for a, b, cop, gap in zip(pairs.a, pairs.b, pairs.coplanar, pairs.gap):
        against.setdefault(int(a), []).append((int(b), bool(cop), float(gap)))
        against.setdefault(int(b), []).append((int(a), bool(cop), float(gap)))
    pieces = {}      # face → list of (polygon rows, hidden)
    for f, others in against.items():
        o, t1, t2 = _frame(c[f, :nv[f]])
        rel = c[f, :nv[f]] - o
        poly = np.column_stack([rel @ t1, rel @ t2, c[f, :nv[f]], uv[f, :nv[f]],
                                np.arange(nv[f], dtype=np.float64)])
        min_area = MIN_PIECE * abs(_area(poly))
        # Each part is visible, hidden, or dropped: of two coplanar faces overlapping, the
        # overlap stays in the smaller object's face (a housing's top: not cut, hidden where it
        # lies against the other) and leaves the larger's (the ceiling's), so one surface is
        # there, not two each seeing what the other sees.
        parts = [(poly, VISIBLE)]
        keeps = []
        for g, cop, gap in others:
            rel_g = c[g, :nv[g]] - o
            outline = np.column_stack([rel_g @ t1, rel_g @ t2])
            if cop and rank[f] < rank[g]:
                keeps.append(outline)
                continue
            if not cop and not free[g].any():
                continue              # a ceiling tile's edges over a housing are no rim
            # Rings past an emitter's rim (a gap has one on a side, see _keep_pressed).
            glow = gap if emits[g] and not cop else 0.0
            inside_state = DROPPED if cop else VISIBLE
            for ring in _outlines(outline, free[g, :nv[g]], glow, element_size):
                lo, hi = ring.min(axis=0), ring.max(axis=0)
                nxt = []
                for p, state in parts:
                    apart = (state == DROPPED or (p[:, :2].max(axis=0) <= lo).any()
                             or (p[:, :2].min(axis=0) >= hi).any())
                    outs, inside = (None, None) if apart else _split(p, ring, min_area)
                    if inside is None:
                        nxt.append((p, state))
                        continue
                    nxt.extend((q, state) for q in outs)
                    nxt.append((inside, max(state, inside_state)))
                parts = nxt
        if keeps:
            parts = [(p, HIDDEN if state == VISIBLE and _centre_inside(p, keeps) else state)
                     for p, state in parts]
        kept = [(p, state == HIDDEN) for p, state in parts if state != DROPPED]
        if len(parts) > 1 or parts[0][1] != VISIBLE:
            pieces[f] = [(q, hid) for p, hid in kept for q in _polygons(p)]
    if not pieces:
        return identity(scene)
    return _assemble(scene, pieces)


def _assemble(scene, pieces):
    """The pieces as a new Geometry, with the maps back to the input faces."""
    geo = scene.geometry
    F = geo.n_faces
    base_uv = geo.face_uv if geo.face_uv is not None else np.zeros((F, 4, 2))
    whole = np.ones(F, bool)
    whole[list(pieces)] = False
    # Faces left whole keep their rows; the pieces of cut ones follow, each face's together.
    faces, face_of = [geo.faces[whole]], [np.flatnonzero(whole)]
    loops, uvs = [geo.face_loops[whole]], [base_uv[whole]]
    hidden = [np.zeros(int(whole.sum()), bool)]
    holder = [np.where(geo.faces[whole] >= 0, np.arange(4)[None, :], -1)]
    verts, n_vert = [geo.vertices], len(geo.vertices)
    for f in sorted(pieces):
        for poly, hid in pieces[f]:
            k = len(poly)
            idx = np.full(4, -1, np.int64)
            idx[:k] = n_vert + np.arange(k)
            n_vert += k
            verts.append(poly[:, 2:5])
            corner = poly[:, 7].round().astype(np.int64)
            lp = np.full(4, -1, np.int64)
            lp[:k] = np.where(corner >= 0, geo.face_loops[f][np.maximum(corner, 0)], -1)
            u = np.zeros((4, 2))
            u[:k] = poly[:, 5:7]
            held = np.full(4, -1, np.int64)
            held[:k] = corner
            faces.append(idx[None])
            face_of.append(np.array([f]))
            loops.append(lp[None])
            uvs.append(u[None])
            hidden.append(np.array([hid]))
            holder.append(held[None])
    parent = np.concatenate(face_of)
    order = np.argsort(parent, kind="stable")
    parent = parent[order]
    new_geo = Geometry(np.concatenate(verts), np.concatenate(faces)[order],
                       geo.face_object[parent], geo.face_material[parent],
                       np.concatenate(loops)[order], geo.object_names,
                       None if geo.face_uv is None else np.concatenate(uvs)[order])
    hidden = np.concatenate(hidden)[order]
    holder = np.concatenate(holder)[order]
    # holder (F', 4): the input corner each piece corner is (−1: a corner a cut made).
    start = np.searchsorted(parent, np.arange(F + 1))
    corner_piece = np.full((F, 4), -1, np.int64)
    corner_slot = np.full((F, 4), -1, np.int64)
    # Only visible pieces show an input corner: one under a face pressed against it (a ceiling
    # vertex under a housing) shows nothing, 0, as Cycles' bake does there (its rays meet the
    # coincident face at once).
    p, k = np.nonzero((holder >= 0) & ~hidden[:, None])
    corner_piece[parent[p], holder[p, k]] = p
    corner_slot[parent[p], holder[p, k]] = k
    return Imprinted(replace(scene, geometry=new_geo), parent, start, hidden, corner_piece,
                     corner_slot)
