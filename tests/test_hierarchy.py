"""The patch hierarchy (Cohen, Greenberg, Immel, Brock 1986): quadtree splits on a shared integer
lattice, conforming output, point location, and adaptive subdivision where the light changes."""
import numpy as np
import pytest

from radiosity_baker.core import BakeSettings, bake_scene
from radiosity_baker.core import demo_scenes as ds
from radiosity_baker.core.demo_scenes import MeshSpec
from radiosity_baker.core.hierarchy import build_hierarchy, refine


def quad_and_triangle():
    verts = np.array([(0, 0, 0), (2, 0, 0), (2, 1, 0), (0, 1, 0), (3, 0, 0), (4, 0, 1), (3, 1, 0.5)],
                     np.float64)
    faces = np.array([[0, 1, 2, 3], [4, 5, 6, -1]])
    return ds.to_scene([MeshSpec("Mixed", verts, faces, "M")], {"M": ((0.5,) * 3, (1.0,) * 3)})


def test_splits_conserve_area_and_share_vertices():
    scene = quad_and_triangle()
    _, area = scene.geometry.face_normals_and_areas()
    h = build_hierarchy(scene, 0.5, 1.0, depth=3)
    for _ in range(2):
        h = refine(scene, h, np.ones(h.n_elements // 2, bool)).hierarchy
    E0 = h.n_elements // 2
    assert set(np.unique(h.leaves.level)) == {2}
    per_face = np.bincount(h.element_face[:E0], h.element_area[:E0], minlength=2)
    assert np.allclose(per_face, area, rtol=1e-12)
    # Every receiver position is unique on its face (vertices are shared, never duplicated).
    R0 = h.n_receivers // 2
    W = h.grid.width
    face = h.receiver_key // (W * W)
    key = np.concatenate([face[:, None], np.round(h.receiver_position[:R0] * 1e9)], axis=1)
    assert len(np.unique(key, axis=0)) == R0
    # Triangles split into triangles, quads into quads.
    assert (h.element_nverts[:E0][h.element_face[:E0] == 1] == 3).all()
    assert (h.element_nverts[:E0][h.element_face[:E0] == 0] == 4).all()


def test_outline_is_conforming_with_t_vertices():
    scene = quad_and_triangle()
    h = build_hierarchy(scene, 0.5, 1.0, depth=3)
    E0 = h.n_elements // 2
    split = np.zeros(E0, bool)
    split[[0, E0 - 1]] = True           # one quad element, one triangle element
    h = refine(scene, h, split).hierarchy
    h = refine(scene, h, h.leaves.level == 1).hierarchy   # and again: two levels of difference
    E0 = h.n_elements // 2
    loops, total = h.element_outline(np.arange(E0))
    assert (total > h.element_nverts[:E0]).any()          # some neighbours carry T-vertices
    # Conforming: each directed edge of a face's elements is matched by its reverse, except on
    # the face's boundary — no edge of one element runs along part of another's.
    starts = np.concatenate([[0], np.cumsum(total)[:-1]])
    for f in range(2):
        edges = set()
        for e in np.flatnonzero(h.element_face[:E0] == f):
            loop = loops[starts[e]:starts[e] + total[e]]
            edges |= {(int(a), int(b)) for a, b in zip(loop, np.roll(loop, -1))}
        inner = [e for e in edges if (e[1], e[0]) not in edges]
        # Unmatched edges lie on the face's boundary: both ends on a face edge.
        pos = h.receiver_position
        corners = scene.geometry.corners()[f][: 4 if f == 0 else 3]
        def on_boundary(p):
            for a, b in zip(corners, np.roll(corners, -1, axis=0)):
                t = np.dot(p - a, b - a) / np.dot(b - a, b - a)
                if -1e-9 <= t <= 1 + 1e-9 and np.linalg.norm(a + t * (b - a) - p) < 1e-9:
                    return True
            return False
        assert all(on_boundary(pos[a]) and on_boundary(pos[b]) for a, b in inner)


def test_locate_interpolates_positions_exactly():
    scene = quad_and_triangle()
    h = build_hierarchy(scene, 0.5, 1.0, depth=3)
    E0 = h.n_elements // 2
    rng = np.random.default_rng(3)
    h = refine(scene, h, rng.random(E0) < 0.5).hierarchy
    corners = scene.geometry.corners()
    pts, faces = [], []
    for f, n in ((0, 4), (1, 3)):
        w = rng.dirichlet(np.ones(n), 200)
        pts.append(w @ corners[f][:n])
        faces.append(np.full(200, f))
    pts, faces = np.concatenate(pts), np.concatenate(faces)
    elem, wts = h.locate(faces, h.grid.world_to_lattice(faces, pts))
    assert (elem >= 0).all()
    back = np.einsum("kc,kcj->kj", wts, h.receiver_position[h.element_vertices[elem]])
    assert np.allclose(back, pts, atol=1e-9)


@pytest.fixture(scope="module")
def shadow_bake():
    specs, mats = ds.shadow_room()
    return bake_scene(ds.to_scene(specs, mats),
                      BakeSettings(element_size=0.4, patch_size=0.8, max_depth=3, element_output=True))


def test_contact_lines_and_shadows_get_fine_elements_walls_stay_coarse(shadow_bake):
    h = shadow_bake.hierarchy
    geo = shadow_bake.scene.geometry
    E0 = h.n_elements // 2
    obj = geo.face_object[h.element_face[:E0]]
    level = h.leaves.level
    name = np.array(geo.object_names)[obj]
    centre = h.receiver_position[h.element_vertices[:E0]].mean(axis=1)
    # Floor elements along box A's contact line (its footprint's edge at x = 0.7, 0.8 ≤ y ≤ 1.4).
    floor = name == "Floor"
    contact = floor & (np.abs(centre[:, 0] - 0.7) < 0.05) & (centre[:, 1] > 0.85) & (centre[:, 1] < 1.35)
    assert contact.any() and (level[contact] == 3).all()
    # The lower walls are lit evenly: their elements stay at the base size (near the ceiling the
    # lamp's grazing light falls off fast, and there they are split).
    wall = np.isin(name, ["Front", "Back", "Left", "Right"]) & (centre[:, 2] < 1.2)
    assert (level[wall] == 0).mean() > 0.8
    assert level[floor].max() == 3 and (level[floor] == 0).any()


def test_absolute_floor_stops_refinement_in_the_dark():
    specs, mats = ds.shadow_room()
    scene = ds.to_scene(specs, mats)
    none = bake_scene(scene, BakeSettings(element_size=0.4, patch_size=0.8, max_depth=3,
                                          element_output=True, subdivision_floor=100.0))
    assert (none.hierarchy.leaves.level == 0).all()


def test_element_budget_is_respected():
    specs, mats = ds.shadow_room()
    r = bake_scene(ds.to_scene(specs, mats), BakeSettings(element_size=0.4, patch_size=0.8, max_depth=3,
                                                          element_output=True, element_budget=700))
    assert r.hierarchy.n_elements // 2 <= 700


def test_new_vertices_gather_like_a_uniform_mesh(shadow_bake):
    # The final gather at new vertices vs a uniform mesh of the finest size solved outright, at
    # the floor points both have: within 10 % relative RMSE (both are estimates; the uniform
    # mesh's shooters are finer).
    specs, mats = ds.shadow_room()
    fine = bake_scene(ds.to_scene(specs, mats), BakeSettings(element_size=0.1, patch_size=0.8,
                                                             max_depth=0))
    geo = fine.scene.geometry
    floor = np.flatnonzero(geo.face_object == geo.object_names.index("Floor"))
    rng = np.random.default_rng(0)
    faces = rng.choice(floor, 400)
    c = geo.corners()[faces]
    w = rng.dirichlet(np.ones(4), 400)
    pts = np.einsum("kc,kcj->kj", w, c)
    a = shadow_bake.radiance_at(faces, pts) @ [0.2126, 0.7152, 0.0722]
    b = fine.radiance_at(faces, pts) @ [0.2126, 0.7152, 0.0722]
    assert np.sqrt(np.mean((a - b) ** 2)) / b.mean() < 0.10


def test_bubble_is_what_interpolation_misses_of_a_quadratic_light():
    # An element's bubble (ray gathering's correction inside elements): the part of a light
    # varying quadratically inside the element that interpolating its corners misses, scaled to
    # 1 at the centre — 2 s(1−s) + 2 t(1−t) on a quad (bilinear weights, or a face's two
    # triangles' barycentrics), 3 (b0 b1 + b1 b2 + b2 b0) on a triangle; 0 at the corners, and
    # its mean over the element 2/3 and 3/4.
    from radiosity_baker.core.hierarchy import bilinear_weights, bubble_weights
    rng = np.random.default_rng(0)
    s, t = rng.random(200000), rng.random(200000)
    quad = bilinear_weights(s, t)
    bq = bubble_weights(np.ones(len(s), bool), quad)
    assert abs(bq.mean() - 2 / 3) < 3e-3
    # A peak a·x² + b·y² (x, y the square's centred coordinates): what the bilinear
    # interpolation of its corners misses is the bubble × its miss at the centre for a round
    # one, and in any proportion its mean is the bubble's.
    for a, b in ((1.0, 1.0), (1.0, 0.0), (0.3, 2.0)):
        def f(x, y):
            return -(a * (2 * x - 1) ** 2 + b * (2 * y - 1) ** 2)
        corners = np.array([f(0, 0), f(1, 0), f(1, 1), f(0, 1)])
        miss = f(s, t) - quad @ corners
        at_centre = f(0.5, 0.5) - corners.mean()
        assert abs(miss.mean() - at_centre * bq.mean()) < 5e-3 * at_centre
        if a == b:
            assert np.allclose(miss, at_centre * bq)
    first = s >= t                                   # the (0, 1, 2) half, then the (0, 2, 3) half
    halves = np.where(first[:, None], np.stack([1 - s, s - t, t, 0 * s], 1),
                      np.stack([1 - t, 0 * s, s, t - s], 1))
    assert np.allclose(bubble_weights(np.ones(len(s), bool), halves), bq)
    w = rng.dirichlet((1, 1, 1), 200000)
    tri = np.column_stack([w, np.zeros(len(w))])
    bt = bubble_weights(np.zeros(len(w), bool), tri)
    assert abs(bt.mean() - 3 / 4) < 3e-3
    # On an equilateral triangle, what linear interpolation misses of a round peak −|x|².
    v = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, np.sqrt(3) / 2]])
    x = w @ v

    def peak(p):
        return -np.sum(p * p, axis=-1)
    miss = peak(x) - w @ peak(v)
    assert np.allclose(miss, (peak(v.mean(axis=0)) - peak(v).mean()) * bt)
    centre = np.array([[0.25] * 4, [1 / 3, 1 / 3, 1 / 3, 0.0]])
    assert np.allclose(bubble_weights(np.array([True, False]), centre), 1.0)
    corner = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0]])
    assert np.allclose(bubble_weights(np.array([True, True, False, False]), corner), 0.0)
