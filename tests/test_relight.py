"""Relight: a bake's geometry work (hierarchy, Embree scene, direct-light visibility, form
factors) is kept per scene, and a bake that changes only colours, emission or light strengths
re-solves with it — the same answer as a bake from scratch, without casting the rays again."""
from dataclasses import replace

import numpy as np
import pytest

from radiosity_baker.core import BakeSettings
from radiosity_baker.core import demo_scenes as ds
from radiosity_baker.core.errors import RadiosityError
from radiosity_baker.core.pipeline import bake_steps, geometry_key
from radiosity_baker.core.scene import POINT, Lights
from radiosity_baker.core.steps import drive

from conftest import corner_radiance, relative_rmse

LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


def shadow_room(lamp_power=40.0, wall=(0.7, 0.7, 0.7), lamp_radiance=60.0):
    specs, mats = ds.shadow_room(3, 3)
    mats = dict(mats, Wall=(wall, (0.0, 0.0, 0.0)), Lamp=((0.0,) * 3, (lamp_radiance,) * 3))
    light = Lights.concat([dict(names="Bulb", kind=POINT, position=(2.2, 0.8, 1.6),
                                direction=(0, 0, -1), axis_u=(1, 0, 0), axis_v=(0, 1, 0),
                                power=(lamp_power, lamp_power * 0.8, lamp_power * 0.5),
                                radius=0.05, soft_falloff=1.0)])
    return ds.to_scene(specs, mats, light)


def rel(a, b):
    la, lb = a.reshape(-1, 3) @ LUMINANCE, b.reshape(-1, 3) @ LUMINANCE
    return float(np.sqrt(np.mean((la - lb) ** 2)) / np.mean(lb))


@pytest.mark.parametrize("solver,depth", [("PROGRESSIVE", 0), ("GAUSS_SEIDEL", 0),
                                          ("RAY_GATHER", 0), ("RAY_GATHER", 1)])
def test_relight_equals_a_fresh_bake_without_new_rays(solver, depth):
    # depth 1: the relight keeps the first bake's mesh refinement (split where its direct light
    # changed fast), a fresh bake refines by the new light, so they agree within 1 %.
    settings = BakeSettings(solver=solver, element_size=0.3, max_depth=depth)
    first = drive(bake_steps(shadow_room(), settings, keep_cache=True))
    try:
        assert first.cache is not None and not first.report.relit
        changed = shadow_room(lamp_power=90.0, wall=(0.3, 0.6, 0.3), lamp_radiance=20.0)
        relit = drive(bake_steps(changed, settings, cache=first.cache))
        fresh = drive(bake_steps(changed, settings))
        assert relit.report.relit and not fresh.report.relit
        assert relit.report.solver == fresh.report.solver == solver
        # The answer changed (greener walls, other light) and equals the fresh bake's: exactly
        # for the deterministic gathering solvers; progressive shooting takes its shots in another
        # order (the cached rows' jitter differs), so within its convergence.
        assert rel(relit.corner_radiance, first.corner_radiance) > 0.2
        tol = 1e-9 if solver != "PROGRESSIVE" and depth == 0 else 0.01
        assert rel(relit.corner_radiance, fresh.corner_radiance) <= tol
        # Geometry work is not redone: no shadow rays to lights, no form-factor rays (the
        # progressive solver may compute a row it had no room to cache; here all fit).
        assert relit.report.rays == 0, relit.report.rays
        assert fresh.report.rays > 10000
        assert relit.report.energy["balance_error"] < 1e-3
    finally:
        first.cache.close()


def test_relight_turns_an_emitter_off_and_on_again():
    # A relight that turns the lamp's emission off (the bulb still on), then back on: ray
    # gathering's kept rows and bubbles name the emitting patches by id (by position among the
    # emitters the relight with none crashed). Off, it keeps the choices its bake made with the
    # lamp lit (the bright surfaces it shoots, the contact lines), so it is within 0.5 % of a
    # fresh bake (measured 0.17 %, as before bubbles); on again, it is the first bake exactly.
    settings = BakeSettings(solver="RAY_GATHER", element_size=0.3, max_depth=0)
    first = drive(bake_steps(shadow_room(), settings, keep_cache=True))
    try:
        off = shadow_room(lamp_radiance=0.0)
        relit = drive(bake_steps(off, settings, cache=first.cache))
        assert relit.report.relit and relit.report.rays == 0
        assert rel(relit.corner_radiance, drive(bake_steps(off, settings)).corner_radiance) < 0.005
        again = drive(bake_steps(shadow_room(), settings, cache=first.cache))
        assert again.report.relit and again.report.rays == 0
        assert rel(again.corner_radiance, first.corner_radiance) <= 1e-9
    finally:
        first.cache.close()


def test_geometry_key_ignores_colours_and_strengths_only():
    scene, settings = shadow_room(), BakeSettings()
    key = geometry_key(scene, settings)
    assert geometry_key(shadow_room(lamp_power=5.0, wall=(0.1, 0.2, 0.3)), settings) == key
    assert geometry_key(scene, settings.with_(unshot_threshold=0.05, max_seconds=9.0)) == key
    moved = replace(scene.lights, position=scene.lights.position + 0.1)
    assert geometry_key(replace(scene, lights=moved), settings) != key
    geo = scene.geometry
    bumped = replace(geo, vertices=geo.vertices + np.array([0.0, 0.0, 1e-4]))
    assert geometry_key(replace(scene, geometry=bumped), settings) != key
    assert geometry_key(scene, settings.with_(element_size=0.2)) != key
    assert geometry_key(scene, settings.with_(visibility_samples=8)) != key


def test_a_changed_geometry_is_baked_from_scratch():
    settings = BakeSettings(solver="RAY_GATHER", element_size=0.3, max_depth=1)
    first = drive(bake_steps(shadow_room(), settings, keep_cache=True))
    try:
        scene = shadow_room()
        geo = scene.geometry
        moved = replace(scene, geometry=replace(geo, vertices=geo.vertices * 1.01))
        again = drive(bake_steps(moved, settings, cache=first.cache, keep_cache=True))
        assert not again.report.relit and again.report.rays > 10000
        assert again.cache is not first.cache
        again.cache.close()
    finally:
        first.cache.close()


# -- Blender: automatic relight on re-bake, the Relight operator, errors -------------------------

def _office(fresh_blend):
    import bpy
    from radiosity_baker.operators import demo
    objects, lamp = demo.office_objects(resolution=2)
    demo.black_world(bpy.context.scene)
    return objects, lamp


def _stack(objects):
    return np.concatenate([corner_radiance(o) for o in objects
                           if o.data.color_attributes.get("Radiosity") is not None])


def _set_wall_colour(rgb):
    import bpy
    node = bpy.data.materials["Wall"].node_tree.nodes["Diffuse BSDF"]
    node.inputs["Color"].default_value = (*rgb, 1.0)


def test_rebake_after_a_colour_change_relights_and_matches_a_fresh_bake(fresh_blend):
    import radiosity_baker
    from radiosity_baker.operators import api
    objects, lamp = _office(fresh_blend)
    # Split Depth 0: the relight keeps the first bake's refinement, a fresh bake refines by the
    # new light; without refinement the two must agree exactly.
    first = radiosity_baker.bake(solver="RAY_GATHER", max_depth=0)
    assert not first.relit and api.relight_cache(fresh_blend) is not None
    before = _stack(objects)
    _set_wall_colour((0.2, 0.5, 0.8))
    lamp.data.energy = 120.0
    relit = radiosity_baker.bake(solver="RAY_GATHER", max_depth=0)   # automatic: colours changed
    assert relit.relit and relit.rays == 0
    ours = _stack(objects)
    assert relative_rmse(ours, before) > 0.1
    fresh = radiosity_baker.bake(solver="RAY_GATHER", max_depth=0, relight="OFF")
    assert not fresh.relit
    assert relative_rmse(ours, _stack(objects)) < 1e-6
    # The Relight operator does the same (and reports a relight).
    _set_wall_colour((0.7, 0.7, 0.7))
    import bpy
    assert bpy.ops.radiosity.relight(solver="RAY_GATHER", max_depth=0) == {"FINISHED"}
    import json
    assert json.loads(fresh_blend.radiosity.last_report)["relit"] is True


def test_relight_refuses_without_a_matching_bake_and_writes_nothing(fresh_blend):
    import bpy
    import radiosity_baker
    from conftest import blend_hash
    objects, lamp = _office(fresh_blend)
    h0 = blend_hash()
    with pytest.raises(RadiosityError, match="Nothing to relight: bake this scene first"):
        radiosity_baker.relight()
    assert blend_hash() == h0
    assert not bpy.ops.radiosity.relight.poll()
    radiosity_baker.bake(solver="RAY_GATHER")
    assert bpy.ops.radiosity.relight.poll()
    objects[0].location.x += 0.05                                  # the geometry moved
    bpy.context.view_layer.update()
    h1 = blend_hash()
    with pytest.raises(RadiosityError, match="geometry, a light's placement"):
        radiosity_baker.relight(solver="RAY_GATHER")
    assert blend_hash() == h1
    # Bake (automatic mode) sees the change and bakes from scratch; Clear drops the cache.
    assert not radiosity_baker.bake(solver="RAY_GATHER").relit
    radiosity_baker.clear()
    assert not bpy.ops.radiosity.relight.poll()


def test_auto_ray_gathers_the_floor_plan():
    # 20 rooms, 112 000 triangles: AUTO picks ray gathering (shooting would be quadratic).
    from radiosity_baker.core.hierarchy import build_hierarchy
    from radiosity_baker.core.pipeline import auto_sizes
    from radiosity_baker.core.scene import validate
    from radiosity_baker.core.solver import choose_solver, matrix_bytes
    specs, mats = ds.floor_plan()
    scene, _ = validate(ds.to_scene(specs, mats))
    assert len(scene.geometry.faces) > 100_000
    settings = BakeSettings()
    h = build_hierarchy(scene, *auto_sizes(scene, settings), depth=settings.max_depth)
    assert matrix_bytes(h) > settings.matrix_budget_mb * 2 ** 20
    assert choose_solver(h, settings) == "RAY_GATHER"


def test_ray_gather_table_grows_linearly_with_the_scene():
    # At most 4 entries (a hit's element corners) per ray from each receiver cluster that has
    # something to gather, and the same per room whether the plan has 1 room or 3.
    per_room = []
    for rooms in ((1, 1), (1, 3)):
        scene = ds.to_scene(*ds.floor_plan(rooms=rooms, cell=0.5))
        settings = BakeSettings(solver="RAY_GATHER", visibility_samples=4)
        r = drive(bake_steps(scene, settings, keep_cache=True))
        try:
            parts = r.cache.rows.saved["ray_gather"]["table"]
            row = np.concatenate([np.repeat(p[0], np.diff(np.append(p[1], len(p[3]))))
                                  for p in parts])
            val = np.concatenate([p[3] for p in parts])
            rep, _ = r.cache.rows.saved["ray_gather"]["clusters"]
            assert len(val) <= 4 * 64 * len(np.unique(row))
            assert len(np.unique(row)) < len(rep)        # outer sides gather nothing
            per_room.append(len(val) / (rooms[0] * rooms[1]))
        finally:
            r.cache.close()
    assert per_room[1] < 1.3 * per_room[0], per_room
