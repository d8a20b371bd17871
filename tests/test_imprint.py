"""Faces pressed against each other are cut along each other's outlines (core/imprint.py): the
pieces tile each input face (less the overlap a coplanar face keeps), pieces under a coplanar
face are hidden and show no input corner, rings follow a lamp's free edges past a gap, and faces
that are only neighbours (a tiled floor) or far apart are left whole."""
import numpy as np

from radiosity_baker.core import BakeSettings, bake_scene
from radiosity_baker.core import demo_scenes as ds
from radiosity_baker.core.demo_scenes import MeshSpec
from radiosity_baker.core.imprint import RING_STEP, imprint

ROOM = (2.0, 2.0, 1.5)
MATERIALS = {"Wall": ((0.6,) * 3, (0.0,) * 3), "Housing": ((0.7,) * 3, (0.0,) * 3),
             "Lamp": ((0.0,) * 3, (20.0,) * 3)}


def _room(extra, resolution=4):
    walls = ds.room_walls(ROOM)
    specs = [MeshSpec(n, *ds.grid_quad(np.asarray(c, float), resolution, resolution), "Wall")
             for n, c in walls.items()]
    return ds.to_scene(specs + extra, MATERIALS)


def _panel(gap):
    x = ROOM[0] - gap
    return MeshSpec("Panel", np.array([(x, 0.7, 0.5), (x, 0.7, 1.0), (x, 1.3, 1.0), (x, 1.3, 0.5)]),
                    np.array([[0, 1, 2, 3]]), "Lamp")


def _areas(geometry):
    return geometry.face_normals_and_areas()[1]


def test_pieces_tile_every_face_and_keep_its_corners():
    scene = _room([ds.box_mesh("Housing", (0.7, 0.7, 1.45), (1.3, 1.3, 1.5), "Housing", 1)])
    imp = imprint(scene, 0.16)
    assert imp.n_cut > 0
    per_face = np.bincount(imp.parent, _areas(imp.scene.geometry), minlength=scene.geometry.n_faces)
    # The ceiling gives up what lies under the housing's top (0.36 m²): one surface is there.
    ceiling = scene.geometry.face_object == scene.geometry.object_names.index("Ceiling")
    assert np.allclose(per_face[~ceiling], _areas(scene.geometry)[~ceiling], rtol=1e-9, atol=1e-12)
    assert np.isclose(_areas(scene.geometry)[ceiling].sum() - per_face[ceiling].sum(), 0.36)
    # Every input corner is shown by a visible piece corner at the same place, but the
    # ceiling vertex under the housing (and the housing's top, wholly against the ceiling):
    # they show nothing, as Cycles' bake, whose rays meet the coincident face at once.
    valid = scene.geometry.faces >= 0
    shown = valid & (imp.corner_piece >= 0)
    pc = imp.scene.geometry.corners()[imp.corner_piece, imp.corner_slot]
    at_corner = np.linalg.norm(pc - scene.geometry.corners(), axis=2) < 1e-12
    assert at_corner[shown].all() and not imp.hidden[imp.corner_piece[shown]].any()
    top = scene.geometry.face_object == scene.geometry.object_names.index("Housing")
    under = valid & ~shown & ~imp.hidden_face[:, None]
    assert under.sum() == 4
    assert np.allclose(scene.geometry.corners()[under], [1.0, 1.0, 1.5])
    assert not shown[imp.hidden_face].any() and imp.hidden_face[top].sum() == 1


def test_a_housing_top_against_the_ceiling_is_hidden():
    scene = _room([ds.box_mesh("Housing", (0.7, 0.7, 1.45), (1.3, 1.3, 1.5), "Housing", 1)])
    imp = imprint(scene, 0.16)
    geo = imp.scene.geometry
    hidden_area = _areas(geo)[imp.hidden]
    # The housing's top (0.36 m²), nothing else: the ceiling under it is gone.
    assert np.isclose(hidden_area.sum(), 0.36)
    top = scene.geometry.face_object == scene.geometry.object_names.index("Housing")
    assert imp.hidden_face.sum() == 1 and imp.hidden_face[top].sum() == 1


def test_rings_follow_a_panel_in_front_of_a_wall():
    gap = 0.001
    scene = _room([_panel(gap)])
    imp = imprint(scene, 0.16)
    geo = imp.scene.geometry
    wall = np.flatnonzero(np.isin(imp.parent, np.flatnonzero(
        scene.geometry.face_object == scene.geometry.object_names.index("Right"))))
    c = geo.corners()[wall]
    ys = np.unique(np.round(c[..., 1], 9))
    # Cuts at the rim (y = 0.7) and at g, 4g, 16g, 64g on either side of it.
    want = [0.7 + s * gap * RING_STEP ** k for k in range(4) for s in (-1, 1)] + [0.7]
    for y in want:
        assert np.isclose(ys, y, atol=1e-9).any(), y


def test_neighbours_and_far_faces_are_left_whole():
    scene = _room([_panel(0.3)])              # a tiled room, a panel well clear of the wall
    imp = imprint(scene, 0.16)
    assert imp.n_cut == 0 and not imp.hidden.any()


def test_a_flush_housing_bakes_within_the_invariants():
    """Strict mode (reciprocity, row sums, energy books) on a room with a flush housing and a
    panel a millimetre from a wall: the pieces are ordinary faces to every solver."""
    lamp = MeshSpec("Lamp", np.array([(0.7, 0.7, 1.45), (0.7, 1.3, 1.45), (1.3, 1.3, 1.45),
                                      (1.3, 0.7, 1.45)]), np.array([[0, 1, 2, 3]]), "Lamp")
    housing = ds.box_mesh("Housing", (0.7, 0.7, 1.45), (1.3, 1.3, 1.5), "Housing", 1,
                          open_bottom=True)
    scene = _room([housing, lamp, _panel(0.001)])
    for solver in ("GAUSS_SEIDEL", "RAY_GATHER", "PROGRESSIVE"):
        r = bake_scene(scene, BakeSettings(solver=solver, strict=True))
        assert r.imprint is not None and np.isfinite(r.corner_radiance).all()
        assert r.corner_radiance.shape[0] == scene.geometry.n_faces


def test_a_relight_that_turns_a_pressed_on_lamp_off_and_on_keeps_the_cut():
    """Which faces emit decides which gaps are cut, and a relight may change it: the relight
    keeps the cut its hierarchy was built on (it raised IndexError when the cut was redone)."""
    from radiosity_baker.core.pipeline import bake_steps
    from radiosity_baker.core.steps import drive
    ceiling_lamp = MeshSpec("Lamp2", np.array([(0.5, 0.5, 1.2), (1.0, 0.5, 1.2), (1.0, 1.0, 1.2),
                                               (0.5, 1.0, 1.2)]), np.array([[0, 1, 2, 3]]), "Lamp2")

    def scene(panel_radiance):
        mats = dict(MATERIALS, Lamp=((0.0,) * 3, (panel_radiance,) * 3),
                    Lamp2=((0.0,) * 3, (5.0,) * 3))
        walls = ds.room_walls(ROOM)
        specs = [MeshSpec(n, *ds.grid_quad(np.asarray(c, float), 4, 4), "Wall")
                 for n, c in walls.items()]
        return ds.to_scene(specs + [_panel(0.001), ceiling_lamp], mats)

    first = drive(bake_steps(scene(20.0), BakeSettings(), keep_cache=True))
    off = drive(bake_steps(scene(0.0), BakeSettings(), cache=first.cache, keep_cache=True))
    on = drive(bake_steps(scene(20.0), BakeSettings(), cache=off.cache, keep_cache=True))
    assert off.report.relit and on.report.relit
    assert off.corner_radiance.sum() < first.corner_radiance.sum()
    assert np.allclose(on.corner_radiance, first.corner_radiance, rtol=1e-6, atol=1e-9)
    for r in (first, off, on):
        if r.cache is not None:
            r.cache.close()
