"""World light: a uniform background at infinity lighting a room through its window, with and
without a portal, against Cycles; what the World's nodes say when they are not read yet."""
import numpy as np
import pytest

import bpy

import radiosity_baker
from radiosity_baker.core import demo_scenes as ds
from radiosity_baker.core.lights import world_irradiance
from radiosity_baker.core.portals import find_openings
from radiosity_baker.core.raycast import RayCaster
from radiosity_baker.core.scene import AREA, RECTANGLE, WORLD, Lights
from radiosity_baker.operators import adapter, demo

import cycles_oracle
from conftest import corner_radiance, relative_rmse


def window_scene(portal, strength=1.0):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    demo.uniform_world(scene, strength=strength)
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    return demo.window_objects(6, portal=portal)


def stacked(objects, values):
    return np.concatenate([values[o.name] for o in objects])


@pytest.fixture(scope="module")
def cycles_window():
    """Cycles' radiance at every corner of the window room (uniform white world, strength 1),
    64 samples per texel × 2 seeds, with the portal (Cycles is unbiased with or without it; the
    portal only lowers its noise): (mean, its noise)."""
    objects = window_scene(portal=True)
    a = stacked(objects, cycles_oracle.bake_corner_radiance(objects, 64, seed=1))
    b = stacked(objects, cycles_oracle.bake_corner_radiance(objects, 64, seed=2))
    return 0.5 * (a + b), relative_rmse(a, b) / 2


def ours(portal, **kw):
    objects = window_scene(portal)
    report = radiosity_baker.bake(side_output="FRONT", **kw)
    return objects, stacked(objects, {o.name: corner_radiance(o) for o in objects}), report


def test_window_room_with_portal_matches_cycles(cycles_window):
    ref, noise = cycles_window
    objects, values, report = ours(portal=True)
    assert np.isfinite(values).all()
    err = relative_rmse(values, ref)
    # Measured: 2.1 % against a reference whose own noise is 1.5 %.
    assert err < 0.05, (err, noise)
    assert not any("World" in w for w in report.warnings)


def test_window_found_in_the_wall_matches_cycles(cycles_window):
    # No portal light: the opening is found in the back wall (core.portals) and sampled as one.
    ref, noise = cycles_window
    objects, values, report = ours(portal=False)
    err = relative_rmse(values, ref)
    # Measured: 2.1 %, as with the portal light.
    assert err < 0.05, (err, noise)


def test_openings_are_holes_in_flat_surfaces():
    specs, mats = ds.window_room(6)
    scene = ds.to_scene(specs, mats)
    found = find_openings(scene.geometry, scene.diagonal, 0.01)
    assert len(found) == 1
    centre, u, v, su, sv, normal = found[0]
    w = ds.WINDOW
    assert np.allclose(centre, w["centre"], atol=1e-9)
    assert sorted([su, sv]) == pytest.approx(sorted([w["width"], w["height"]]))
    assert abs(abs(normal[1]) - 1) < 1e-9
    # A closed room, a lone floor (only an outer border) and the Cornell box's walls: none.
    closed = ds.to_scene(*ds.shadow_room(3, 3))
    assert find_openings(closed.geometry, closed.diagonal, 0.01) == []
    floor = ds.to_scene([specs[0]], mats)
    assert find_openings(floor.geometry, floor.diagonal, 0.01) == []
    # A hole smaller than the threshold is not worth its rays.
    assert find_openings(scene.geometry, scene.diagonal, 1.5) == []


def test_window_room_without_any_portal_is_unbiased(cycles_window):
    # With no portal at all (Find Windows off) the sky is found by cosine-weighted rays:
    # noisier per corner (the window is a small part of each hemisphere), but every wall's
    # mean agrees with Cycles.
    ref, _ = cycles_window
    # (No subdivision: the cosine rays' noise would split elements it has no business with.)
    objects, values, _ = ours(portal=False, auto_portals=False, max_depth=0)
    off = 0
    for o in objects:
        n = len(o.data.loops)
        mine, theirs = values[off:off + n], ref[off:off + n]
        off += n
        ratio = mine.mean(axis=0) / theirs.mean(axis=0)
        assert np.all(np.abs(ratio - 1) < 0.06), (o.name, ratio)


def test_world_strength_is_a_relight():
    objects = window_scene(portal=True, strength=1.0)
    radiosity_baker.bake(side_output="FRONT")
    first = np.concatenate([corner_radiance(o) for o in objects])
    bpy.context.scene.world.node_tree.nodes["Background"].inputs["Strength"].default_value = 2.0
    report = radiosity_baker.relight(side_output="FRONT")
    second = np.concatenate([corner_radiance(o) for o in objects])
    assert report.relit
    assert report.rays == 0
    assert np.allclose(second, 2.0 * first, rtol=1e-6, atol=1e-9)


def test_open_sky_irradiance_is_pi_times_radiance():
    # A floor under an open uniform sky of radiance 1 gets E = π; under a portal the size of
    # the whole sky opening, the same, without any cosine rays.
    v, f = ds.grid_quad([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], 1, 1)
    caster = RayCaster(v[f[:, [0, 1, 2, 0, 2, 3]].reshape(-1, 3)].reshape(-1, 3, 3))
    pts = np.array([[0.5, 0.5, 0.0], [0.2, 0.7, 0.0]])
    nrm = np.tile([0.0, 0.0, 1.0], (2, 1))
    sky = Lights.concat([dict(names="World", kind=WORLD, power=(1, 1, 1))])
    rng = np.random.default_rng(0)
    E = world_irradiance(sky, pts, nrm, caster, 1e-6, 16, 256, rng, far=100.0)
    assert np.allclose(E, np.pi)
    portal = dict(names="Portal", kind=AREA, shape=RECTANGLE, position=(0.5, 0.5, 1.0),
                  direction=(0, 0, -1), axis_u=(1, 0, 0), axis_v=(0, 1, 0), size_u=1e4,
                  size_v=1e4, portal=1.0)
    with_portal = Lights.concat([dict(names="World", kind=WORLD, power=(1, 1, 1)), portal])
    E = world_irradiance(with_portal, pts, nrm, caster, 1e-6, 16, 256, rng, far=100.0)
    assert np.allclose(E, np.pi, rtol=1e-3)


def sky_scene():
    """The floor and box of :func:`environment_scene` under a Sky Texture (no sun disc)."""
    objects = environment_scene()
    tree = bpy.context.scene.world.node_tree
    sky = tree.nodes.new("ShaderNodeTexSky")
    sky.sun_disc = False
    sky.sun_elevation = 0.5
    tree.links.new(sky.outputs["Color"], tree.nodes["Background"].inputs["Color"])
    tree.nodes["Background"].inputs["Strength"].default_value = 0.5
    return objects


def test_sky_texture_is_rendered_and_lights_like_cycles():
    # A background the exporter cannot read node by node is rendered by Cycles into an
    # equirectangular map: what Cycles' own rays see.
    objects = sky_scene()
    before = (len(bpy.data.scenes), len(bpy.data.cameras), len(bpy.data.images))
    export = adapter.export_scene(bpy.context)
    assert (len(bpy.data.scenes), len(bpy.data.cameras), len(bpy.data.images)) == before
    assert export.scene.environment is not None and not export.scene.warnings
    radiosity_baker.bake(side_output="FRONT", world_samples=256)
    mine = stacked(objects, {o.name: corner_radiance(o) for o in objects})
    a = stacked(objects, cycles_oracle.bake_corner_radiance(objects, 32, seed=1))
    b = stacked(objects, cycles_oracle.bake_corner_radiance(objects, 32, seed=2))
    ref, noise = 0.5 * (a + b), relative_rmse(a, b) / 2
    err = relative_rmse(mine, ref)
    assert np.sqrt(max(err ** 2 - noise ** 2, 0.0)) < 0.05, (err, noise)


def test_portal_without_world_light_warns():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    demo.black_world(bpy.context.scene)
    demo.window_objects(4, portal=True)
    export = adapter.export_scene(bpy.context)
    assert any("Portal" in w for w in export.scene.warnings)
    portal = export.scene.lights.portal > 0
    assert portal.sum() == 1 and np.all(export.scene.lights.power[portal] == 0)


def test_sun_patch_through_the_window_is_placed_as_in_cycles():
    # A sun shining in through the window, under the white sky: the lit patch on the floor —
    # its corners above half the floor's brightest — agrees with Cycles' corner by corner, except
    # within two grid cells of Cycles' patch edge (the issue's "edges within 2 elements").
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    demo.uniform_world(scene)
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    objects = demo.window_objects(12, sun=(3.0, (0.3, -0.8, -0.5)))
    floor = next(o for o in objects if o.name == "Floor")
    report = radiosity_baker.bake(side_output="FRONT")
    assert report.unshot_fraction < 0.02
    mine = corner_radiance(floor) @ np.array([0.2126, 0.7152, 0.0722])
    theirs = cycles_oracle.bake_corner_radiance([floor], 16, seed=3)["Floor"] @ \
        np.array([0.2126, 0.7152, 0.0722])
    pos = np.array([floor.data.vertices[l.vertex_index].co[:2] for l in floor.data.loops])
    lit_mine, lit_theirs = mine > 0.5 * mine.max(), theirs > 0.5 * theirs.max()
    assert 20 < lit_theirs.sum() < len(pos) / 2       # a patch, not the whole floor
    cell = 3.0 / 12
    for k in np.flatnonzero(lit_mine != lit_theirs):
        other = pos[lit_theirs != lit_theirs[k]]
        assert np.min(np.linalg.norm(other - pos[k], axis=1)) <= 2 * cell + 1e-9
    centre = lambda lit, w: (pos[lit] * w[lit, None]).sum(axis=0) / w[lit].sum()
    assert np.linalg.norm(centre(lit_mine, mine) - centre(lit_theirs, theirs)) < cell
    assert abs(lit_mine.sum() / lit_theirs.sum() - 1) < 0.1
    # The patch's brightness too: the lit corners' mean within 5 %.
    assert abs(mine[lit_theirs].mean() / theirs[lit_theirs].mean() - 1) < 0.05


def environment_scene(world_samples_image=(64, 32)):
    """A 4 × 4 m floor with a 1 m box under an equirectangular sky: warm light from +x, cool
    from −x above the horizon, a dark ground below (a float image built per Cycles' mapping)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    W, H = world_samples_image
    u = (np.arange(W) + 0.5) / W
    v = (np.arange(H) + 0.5) / H
    phi = -2 * np.pi * u[None, :] + np.pi
    theta = -np.pi * v[:, None] + np.pi
    d = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi),
                  np.cos(theta) + 0 * phi], axis=-1)                       # (H, W, 3)
    warm, cool, ground = np.array([1.0, 0.8, 0.6]), np.array([0.1, 0.2, 0.4]), np.array([0.05] * 3)
    px = np.where((d[..., 2] < 0)[..., None], ground, np.where((d[..., 0] > 0)[..., None], warm, cool))
    image = bpy.data.images.new("Sky", W, H, float_buffer=True)
    image.pixels.foreach_set(np.concatenate([px, np.ones((H, W, 1))], axis=2).astype(np.float32).ravel())
    world = demo.uniform_world(scene, strength=2.0)
    tree = world.node_tree
    env = tree.nodes.new("ShaderNodeTexEnvironment")
    env.image = image
    tree.links.new(env.outputs["Color"], tree.nodes["Background"].inputs["Color"])
    floor = ds.MeshSpec("Floor", *ds.grid_quad([(-2, -2, 0), (2, -2, 0), (2, 2, 0), (-2, 2, 0)], 8, 8),
                        "Wall")
    box = ds.box_mesh("Box", (-0.5, -0.5, 0.0), (0.5, 0.5, 1.0), "Wall", 4, open_bottom=True)
    return demo.build_specs([floor, box], {"Wall": ((0.7, 0.7, 0.7), (0.0, 0.0, 0.0))})


def test_environment_map_lights_like_cycles():
    objects = environment_scene()
    export = adapter.export_scene(bpy.context)
    assert export.scene.environment is not None
    assert (export.scene.lights.kind == WORLD).sum() == 3
    assert not export.scene.warnings
    radiosity_baker.bake(side_output="FRONT", world_samples=256)
    mine = stacked(objects, {o.name: corner_radiance(o) for o in objects})
    a = stacked(objects, cycles_oracle.bake_corner_radiance(objects, 32, seed=1))
    b = stacked(objects, cycles_oracle.bake_corner_radiance(objects, 32, seed=2))
    ref, noise = 0.5 * (a + b), relative_rmse(a, b) / 2
    err = relative_rmse(mine, ref)
    # Measured: 1.6 % against a reference of 0.8 % noise (1.4 % corrected); means within 0.1 %.
    assert np.sqrt(max(err ** 2 - noise ** 2, 0.0)) < 0.05, (err, noise)
    # The map's direction: the box's +x side is lit warm, its −x side cool, as in Cycles.
    box = next(o for o in objects if o.name == "Box")
    n = np.array([p.normal[:] for p in box.data.polygons])
    faces = np.array([p.index for p in box.data.polygons for _ in p.loop_indices])
    values = corner_radiance(box)
    plus, minus = n[faces, 0] > 0.9, n[faces, 0] < -0.9
    warm_side = values[plus, 0].mean() / values[plus, 2].mean()
    cool_side = values[minus, 0].mean() / values[minus, 2].mean()
    assert warm_side > 1.3 > cool_side, (warm_side, cool_side)
