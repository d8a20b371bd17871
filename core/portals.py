"""Window openings found in the geometry: holes in planar surfaces become portals.

The World's light enters an interior through its openings. Found by cosine-weighted rays alone
it is noisy (a window is a small part of each hemisphere); through a portal it is the opening's
exact form factor times the share of shadow rays that escape (:mod:`core.lights`). Users may mark
portals (Cycles' Portal area lights); :func:`find_openings` finds the usual case itself: a hole
cut in a planar surface — a loop of *open* edges (used by one face only, after welding corners
that coincide, across objects) that lies in one plane, with the faces along it outside the loop.
A surface's outer border is a loop too, but its faces lie inside it, and a slit between faces
that do not share vertices encloses no area: neither becomes a portal.

Each opening becomes a rectangle (its loop's bounding rectangle in the plane, oriented by the
loop's principal axes) facing both ways. A rectangle larger than the opening costs rays, not
accuracy: rays through the part that is wall are blocked like any other.
"""
import numpy as np

from .scene import AREA, RECTANGLE, Lights

#: Corners closer than this fraction of the scene diagonal are the same point.
_WELD = 1e-6
#: An opening's loop may leave its plane by this fraction of its size.
_PLANAR = 1e-3
#: Most openings made into portals (the largest first): each costs light samples per receiver.
MAX_OPENINGS = 16


def _loops(edges):
    """Simple closed loops of an undirected edge list (k, 2): lists of vertex ids in order;
    components that are not a single cycle (a vertex of degree ≠ 2) are skipped."""
    adj = {}
    for a, b in edges:
        adj.setdefault(a, []).append(b)
        adj.setdefault(b, []).append(a)
    seen = set()
    out = []
    for start in adj:
        if start in seen:
            continue
        # The component, and whether it is one cycle.
        comp, stack = [], [start]
        seen.add(start)
        while stack:
            v = stack.pop()
            comp.append(v)
            for w in adj[v]:
                if w not in seen:
                    seen.add(w)
                    stack.append(w)
        if any(len(adj[v]) != 2 for v in comp):
            continue
        loop, prev, cur = [start], None, start
        while True:
            nxt = adj[cur][0] if adj[cur][0] != prev else adj[cur][1]
            if nxt == start:
                break
            loop.append(nxt)
            prev, cur = cur, nxt
        out.append(loop)
    return out


def _inside(poly, pts):
    """(k,) bool: 2D points inside the polygon (m, 2) (even-odd rule)."""
    x, y = pts[:, 0:1], pts[:, 1:2]
    x0, y0 = poly[:, 0][None], poly[:, 1][None]
    x1, y1 = np.roll(poly[:, 0], -1)[None], np.roll(poly[:, 1], -1)[None]
    cross = ((y0 > y) != (y1 > y)) & (x < (x1 - x0) * (y - y0) / np.where(y1 != y0, y1 - y0, 1e-300) + x0)
    return cross.sum(axis=1) % 2 == 1


def find_openings(geo, diagonal, min_area):
    """Holes in planar surfaces, as rectangles.

    Parameters
    ----------
    geo : Geometry
    diagonal : float — the scene's size (welding and flatness are relative to it)
    min_area : float — smaller openings are ignored

    Returns
    -------
    list of (centre (3,), axis_u (3,), axis_v (3,), size_u, size_v, normal (3,)) — unit axes,
    largest opening first, at most :data:`MAX_OPENINGS`.
    """
    corners = geo.corners()
    nv = np.where(geo.is_quad, 4, 3)
    pts = corners.reshape(-1, 3)
    key = np.round(pts / (_WELD * diagonal)).astype(np.int64)
    _, vid = np.unique(key, axis=0, return_inverse=True)
    vid = vid.reshape(-1, 4)
    # Undirected edges of every face, with the face they belong to.
    a, b, f = [], [], []
    for k in range(4):
        use = k < nv
        nxt = np.where(k + 1 < nv, k + 1, 0)
        a.append(vid[use, k])
        b.append(vid[np.flatnonzero(use), nxt[use]])
        f.append(np.flatnonzero(use))
    a, b, f = np.concatenate(a), np.concatenate(b), np.concatenate(f)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    ok = lo != hi
    lo, hi, f = lo[ok], hi[ok], f[ok]
    pair = lo * (vid.max() + 1) + hi
    uniq, first, count = np.unique(pair, return_index=True, return_counts=True)
    open_idx = first[count == 1]
    if len(open_idx) == 0:
        return []
    edges = np.stack([lo[open_idx], hi[open_idx]], axis=1)
    edge_face = {(int(x), int(y)): int(ff) for (x, y), ff in zip(edges, f[open_idx])}
    where = np.zeros((vid.max() + 1, 3))
    where[vid.ravel()] = pts
    centroid = np.where(geo.is_quad[:, None], corners.mean(axis=1), corners[:, :3].mean(axis=1))
    found = []
    for loop in _loops(edges.tolist()):
        if len(loop) < 3:
            continue
        p = where[loop]
        c = p.mean(axis=0)
        _, s, vt = np.linalg.svd(p - c)
        normal = vt[2]
        size = max(float(np.ptp(p @ vt[0])), 1e-300)
        if np.abs((p - c) @ normal).max() > _PLANAR * size:
            continue
        u, v = vt[0], vt[1]
        poly = np.stack([(p - c) @ u, (p - c) @ v], axis=1)
        area = 0.5 * abs(np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1]))
        if area < min_area:
            continue
        # A hole: the faces along the loop lie outside it (a border has them inside).
        faces = [edge_face.get((min(x, y), max(x, y))) for x, y in zip(loop, loop[1:] + loop[:1])]
        fc = centroid[[q for q in faces if q is not None]]
        coplanar = np.abs((fc - c) @ normal) < _PLANAR * size
        if not coplanar.any():
            continue
        fc2 = np.stack([(fc[coplanar] - c) @ u, (fc[coplanar] - c) @ v], axis=1)
        if _inside(poly, fc2).mean() > 0.5:
            continue
        lo2, hi2 = poly.min(axis=0), poly.max(axis=0)
        centre = c + u * (lo2[0] + hi2[0]) / 2 + v * (lo2[1] + hi2[1]) / 2
        found.append((area, centre, u, v, float(hi2[0] - lo2[0]), float(hi2[1] - lo2[1]), normal))
    found.sort(key=lambda x: -x[0])
    return [x[1:] for x in found[:MAX_OPENINGS]]


def opening_portals(openings):
    """Portal area-light records (both faces of every opening) for :meth:`Lights.concat`."""
    recs = []
    for i, (centre, u, v, su, sv, n) in enumerate(openings):
        for side, d in (("in", n), ("out", -n)):
            # An area light's axes: X = u, Y = v, emitting along −Z = d, so Z = −d; keep the
            # frame right-handed (u × v = Z).
            vv = v if np.dot(np.cross(u, v), -d) > 0 else -v
            recs.append(dict(names=f"Opening {i + 1} ({side})", kind=AREA, shape=RECTANGLE,
                             position=centre, direction=d, axis_u=u, axis_v=vv, size_u=su,
                             size_v=sv, portal=1.0))
    return recs


def with_openings(lights, geo, diagonal, min_area):
    """``lights`` plus a portal for each opening found, when it has world light and no portal
    of its own (a user's portals say where the openings are)."""
    from .scene import WORLD
    if not len(lights) or not (lights.kind == WORLD).any() or (lights.portal > 0).any():
        return lights, 0
    openings = find_openings(geo, diagonal, min_area)
    if not openings:
        return lights, 0
    items = [{name: (getattr(lights, name)[i] if name != "names" else lights.names[i])
              for name in Lights.__dataclass_fields__} for i in range(len(lights))]
    return Lights.concat(items + opening_portals(openings)), len(openings)
