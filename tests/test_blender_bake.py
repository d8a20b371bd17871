"""The Blender side with real bpy: export, write-back, clear, bad input, options, CLI."""
import math
import os
import subprocess
import sys

import bpy
import numpy as np
import pytest

from conftest import blend_hash, corner_radiance
import scenes
from radiosity_baker.core.demo_scenes import closed_box, grid_quad
from radiosity_baker.operators.demo import mesh_object, new_material


def _furnace_objects(rho=0.9, le=1.0):
    mat = new_material("Furnace", (rho, rho, rho))
    # Emission and reflection together: Principled BSDF with base colour ρ and emission Le.
    tree = mat.node_tree
    tree.nodes.clear()
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    bsdf = tree.nodes.new("ShaderNodeBsdfPrincipled")
    bsdf.inputs["Base Color"].default_value = (rho, rho, rho, 1)
    bsdf.inputs["Emission Color"].default_value = (1, 1, 1, 1)
    bsdf.inputs["Emission Strength"].default_value = le
    tree.links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    return [mesh_object(s.name, s.vertices, s.faces, mat) for s in closed_box(resolution=3)]


def test_furnace_cube_from_blender_every_corner(fresh_blend):
    # Closed cube, every face emits Le = 1 and reflects ρ = 0.9 (Principled BSDF read through the
    # adapter): every corner within 0.5 % of Le/(1−ρ) = 10 (reference-data.md, white furnace).
    import radiosity_baker
    objects = _furnace_objects()
    report = radiosity_baker.bake()
    for obj in objects:
        values = corner_radiance(obj)
        assert np.allclose(values, 10.0, rtol=5e-3), (obj.name, values.min(), values.max())
    assert set(report.objects) == {o.name for o in objects}
    attrs = objects[0].data.color_attributes
    assert attrs.active_color.name == "Radiosity" and attrs[attrs.render_color_index].name == "Radiosity"


def _floor_under_sun(flip):
    mat = new_material("Floor", (0.5, 0.5, 0.5))
    v, f = grid_quad([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], 4, 4)
    if flip:
        f = f[:, ::-1]
    floor = mesh_object("Floor", v, f, mat)
    scenes.add_light("SUN", (0, 0, 3), (math.radians(30), 0, 0), energy=2.0)
    scenes.black_world(bpy.context.scene)
    return floor


def test_flipped_floor_is_lit_like_a_correct_one(fresh_blend):
    import radiosity_baker
    floor = _floor_under_sun(flip=False)
    radiosity_baker.bake()
    normal = corner_radiance(floor)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    floor = _floor_under_sun(flip=True)
    radiosity_baker.bake()
    flipped = corner_radiance(floor)
    # Sun strength 2 at 30°: E = 2 cos 30°, radiance ρE/π (Cycles' sun convention).
    expected = 0.5 * 2.0 * math.cos(math.radians(30)) / math.pi
    assert np.allclose(normal, expected, rtol=1e-3)
    assert np.allclose(np.sort(flipped.ravel()), np.sort(normal.ravel()), rtol=1e-6)
    # Cycles' convention on request: the normal side only, which faces away from the sun.
    radiosity_baker.bake(side_output="FRONT")
    assert corner_radiance(floor).max() < 1e-6


def _lit_room():
    objects = scenes.room(resolution=3)
    scenes.add_light("POINT", (1.0, 1.0, 1.0), energy=50.0)
    return objects


def test_no_emitter_is_a_clear_error_and_leaves_the_file(fresh_blend):
    import radiosity_baker
    from radiosity_baker.core.errors import NoLightError
    scenes.room(resolution=2)
    before = blend_hash()
    with pytest.raises(NoLightError, match="Nothing emits light"):
        radiosity_baker.bake()
    assert blend_hash() == before


def test_zero_area_faces_name_the_object_and_leave_the_file(fresh_blend):
    import radiosity_baker
    from radiosity_baker.core.errors import InvalidGeometryError
    _lit_room()
    mesh_object("Sliver", np.array([(0.5, 0.5, 0.5), (0.6, 0.5, 0.5), (0.7, 0.5, 0.5)]),
                np.array([[0, 1, 2]]), new_material("S", (0.5, 0.5, 0.5)))
    before = blend_hash()
    with pytest.raises(InvalidGeometryError, match="'Sliver'"):
        radiosity_baker.bake()
    assert blend_hash() == before
    report = radiosity_baker.bake(skip_degenerate=True)
    assert any("'Sliver'" in w for w in report.warnings)


def test_nan_vertex_names_the_object_and_leaves_the_file(fresh_blend):
    import radiosity_baker
    from radiosity_baker.core.errors import InvalidGeometryError
    _lit_room()
    bad = mesh_object("Broken", *grid_quad([(0.2, 0.2, 0.2), (0.4, 0.2, 0.2), (0.4, 0.4, 0.2),
                                            (0.2, 0.4, 0.2)], 1, 1), new_material("B", (0.5,) * 3))
    bad.data.vertices[0].co.x = float("nan")
    before = blend_hash()
    with pytest.raises(InvalidGeometryError, match="'Broken'.*NaN"):
        radiosity_baker.bake()
    assert blend_hash() == before


def test_user_attribute_with_the_same_name_is_not_overwritten(fresh_blend):
    import radiosity_baker
    from radiosity_baker.core.errors import RadiosityError
    objects = _lit_room()
    objects[0].data.color_attributes.new("Radiosity", "BYTE_COLOR", "POINT")
    before = blend_hash()
    with pytest.raises(RadiosityError, match="did not create"):
        radiosity_baker.bake()
    assert blend_hash() == before
    report = radiosity_baker.bake(attribute_name="GI")
    assert "GI" in objects[0].data.color_attributes and report.objects


def test_bake_then_clear_restores_everything(fresh_blend):
    import radiosity_baker
    objects = _lit_room()
    objects[0].data.uv_layers.new(name="UVMap")
    objects[0].data.color_attributes.new("Paint", "FLOAT_COLOR", "CORNER")
    before = blend_hash()
    radiosity_baker.bake(material_hookup=True)
    mat = objects[0].material_slots[0].material
    assert any(n.name.startswith("RB_") for n in mat.node_tree.nodes)
    assert mat.node_tree.nodes["RB_Output"].is_active_output
    radiosity_baker.bake(material_hookup=True)      # a re-bake reuses what it made
    assert blend_hash() != before
    radiosity_baker.clear()
    assert blend_hash() == before
    assert objects[0].data.color_attributes.active_color.name == "Paint"


def test_refined_copy_holds_element_resolution(fresh_blend):
    import radiosity_baker
    mat = new_material("Wall", (0.6, 0.6, 0.6))
    # A coarse room: each wall a single quad.
    objects = [mesh_object(s.name, s.vertices, s.faces, mat) for s in closed_box((2, 2, 2), resolution=1)]
    scenes.add_light("POINT", (0.3, 0.2, 0.5), energy=80.0)
    report = radiosity_baker.bake(output="REFINED_COPY", element_size=0.25)
    copies = [bpy.data.objects[n] for n in report.objects]
    assert len(copies) == len(objects)
    assert all(len(c.data.polygons) >= 64 for c in copies)
    assert all("Radiosity" in c.data.color_attributes for c in copies)
    values = np.concatenate([corner_radiance(c) for c in copies])
    assert np.isfinite(values).all() and values.std() > 0.01      # it shows the falloff
    assert all("Radiosity" not in o.data.color_attributes for o in objects)
    radiosity_baker.clear()
    assert not [o for o in bpy.data.objects if o.name.endswith("_radiosity")]


def test_selected_only_writes_only_the_selection(fresh_blend):
    import radiosity_baker
    objects = _lit_room()
    for o in objects:
        o.select_set(o.name == "Floor")
    report = radiosity_baker.bake(selected_only=True)
    assert list(report.objects) == ["Floor"]
    assert "Radiosity" not in objects[1].data.color_attributes


def test_modifiers_and_instances_are_evaluated(fresh_blend):
    import radiosity_baker
    objects = scenes.room(resolution=4)
    scenes.add_light("POINT", (1.0, 1.0, 1.0), energy=50.0)
    radiosity_baker.bake()
    floor = objects[0]
    vi = np.array([l.vertex_index for l in floor.data.loops])
    centre = np.array([np.allclose(floor.data.vertices[i].co[:2], (1.0, 1.0)) for i in vi])
    lit = corner_radiance(floor)[centre].mean()
    # An instanced collection (a 0.2 m square at 0.3 m, right under the light) must shadow the
    # floor's centre; a Subdivision modifier changes the front wall's topology, so the wall
    # still lights the room but cannot take the attribute (a warning says so).
    coll = bpy.data.collections.new("Props")
    mesh_object("Box", *grid_quad([(-0.1, -0.1, 0.3), (0.1, -0.1, 0.3), (0.1, 0.1, 0.3),
                                   (-0.1, 0.1, 0.3)], 1, 1),
                new_material("Box", (0.5,) * 3), collection=coll)
    inst = bpy.data.objects.new("Props", None)
    inst.instance_type = "COLLECTION"
    inst.instance_collection = coll
    inst.location = (1.0, 1.0, 0.0)
    bpy.context.scene.collection.objects.link(inst)
    objects[1].modifiers.new("Sub", "SUBSURF")
    report = radiosity_baker.bake()
    assert any("Front" in w and "topology" in w for w in report.warnings)
    assert "Front" not in report.objects and "Floor" in report.objects
    shadowed = corner_radiance(floor)[centre].mean()
    # The box removes the direct light there (ρ/π · P/(4π) / 1 m², Cycles' point convention)
    # and a little of the ceiling's, but most of the white room's indirect light remains.
    direct = 0.6 / math.pi * 50.0 / (4 * math.pi)
    assert 0.6 * (lit - direct) < shadowed < lit - 0.8 * direct


def test_operator_bake_and_clear(fresh_blend):
    _lit_room()
    bpy.context.scene.radiosity.unshot_threshold = 2.0
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    assert "Radiosity" in bpy.data.objects["Floor"].data.color_attributes
    assert bpy.context.scene.radiosity.last_report
    assert bpy.ops.radiosity.clear() == {"FINISHED"}
    assert "Radiosity" not in bpy.data.objects["Floor"].data.color_attributes


def test_operator_reports_bad_input_as_an_error_report(fresh_blend):
    # The operator catches RadiosityError and reports it; called from Python, Blender turns an
    # ERROR report of a cancelled operator into a RuntimeError carrying the message.
    scenes.room(resolution=2)
    before = blend_hash()
    with pytest.raises(RuntimeError, match="Nothing emits light"):
        bpy.ops.radiosity.bake()
    assert blend_hash() == before


def test_cli_bakes_the_demo(tmp_path):
    out = tmp_path / "cornell.blend"
    png = tmp_path / "cornell.png"
    cli = os.path.join(os.path.dirname(sys.executable), "radiosity-bake")
    run = subprocess.run([cli, "--demo", "cornell", "-o", str(out), "--render", str(png),
                          "--report", str(tmp_path / "r.json")], capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    assert out.stat().st_size > 10000 and png.stat().st_size > 10000
    assert "radiosity:" in run.stdout            # progress lines in background mode


def test_cli_fails_with_message_on_bad_file(tmp_path):
    cli = os.path.join(os.path.dirname(sys.executable), "radiosity-bake")
    run = subprocess.run([cli, str(tmp_path / "missing.blend"), "-o", str(tmp_path / "o.blend")],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 1 and "cannot open" in run.stderr
    # A file with nothing that emits light: exit 1 with the engine's message, nothing written.
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scenes.room(resolution=2)
    dark = tmp_path / "dark.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(dark))
    run = subprocess.run([cli, str(dark), "-o", str(tmp_path / "o.blend")], capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 1 and "Nothing emits light" in run.stderr
    assert not (tmp_path / "o.blend").exists()


def test_cli_bakes_a_blend_file_end_to_end(fresh_blend, tmp_path):
    from radiosity_baker.operators.demo import cornell_scene
    cornell_scene(resolution=4)
    src = tmp_path / "cornell in.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(src))
    out = tmp_path / "baked.blend"
    cli = os.path.join(os.path.dirname(sys.executable), "radiosity-bake")
    run = subprocess.run([cli, str(src), "-o", str(out), "--preset", "preview",
                          "--report", str(tmp_path / "r.json")], capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    progress = [l for l in run.stdout.splitlines() if l.startswith("radiosity:")]
    assert 2 <= len(progress) <= 40                 # throttled progress lines
    bpy.ops.wm.open_mainfile(filepath=str(out))
    floor = bpy.data.objects["Floor"]
    rgb = corner_radiance(floor)
    assert np.isfinite(rgb).all() and rgb.mean() > 0.01
    import json
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["unshot_fraction"] <= 0.05 and "Floor" in rep["objects"]   # the preview preset


def test_python_expr_usage_fails_with_the_message_on_a_scene_without_lights(tmp_path):
    # The docs' `blender -b file.blend --python-expr ...` line, run with the bpy module: the
    # operator's error becomes an exception, and the process exits non-zero with the message.
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scenes.room(resolution=2)
    dark = tmp_path / "dark.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(dark))
    expr = ("import bpy, radiosity_baker; radiosity_baker.register(); "
            f"bpy.ops.wm.open_mainfile(filepath={str(dark)!r}); "
            "bpy.ops.radiosity.bake(); bpy.ops.wm.save_mainfile()")
    before = dark.read_bytes()
    run = subprocess.run([sys.executable, "-c", expr], capture_output=True, text=True, timeout=300)
    assert run.returncode != 0 and "Nothing emits light" in run.stderr
    assert dark.read_bytes() == before


def test_ngons_and_mirrored_objects(fresh_blend):
    # An octagon (n-gon → triangulated in export, written back to its own corners) and a quad
    # grid mirrored by a negative scale: both lie flat under a sun of strength 2 at 0°, so every
    # corner must show ρ·S/π exactly (Cycles' sun convention).
    import radiosity_baker
    mat = new_material("Floor", (0.5, 0.5, 0.5))
    t = np.linspace(0, 2 * np.pi, 9)[:-1]
    octagon = mesh_object("Octagon", np.stack([np.cos(t), np.sin(t), np.zeros(8)], 1),
                          np.array([list(range(8))]), mat)
    mirrored = mesh_object("Mirrored", *grid_quad([(2, -1, 0), (4, -1, 0), (4, 1, 0), (2, 1, 0)], 3, 3), mat)
    mirrored.scale = (-1.0, 1.0, 1.0)
    scenes.add_light("SUN", (0, 0, 3), energy=2.0)
    scenes.black_world(bpy.context.scene)
    bpy.context.view_layer.update()
    radiosity_baker.bake()
    for obj in (octagon, mirrored):
        assert np.allclose(corner_radiance(obj), 0.5 * 2.0 / np.pi, rtol=1e-4), obj.name


def test_refined_copy_is_adaptive_and_conforming(fresh_blend):
    # The shadow scene (boxes under a small lamp) as a refined copy: elements are split where
    # the light changes (several sizes in one mesh), and the copy is conforming — every edge
    # inside a face's element mesh is shared by exactly two polygons, because coarse elements
    # carry their finer neighbours' corners on their edges (no T-junction cracks).
    import radiosity_baker
    from radiosity_baker.core import demo_scenes
    from radiosity_baker.operators import demo
    demo.build_specs(*demo_scenes.shadow_room())
    demo.black_world(bpy.context.scene)
    report = radiosity_baker.bake(output="REFINED_COPY", element_size=0.4, patch_size=0.8,
                                  max_depth=3, selected_only=False)
    assert len(report.element_levels) == 4 and report.element_levels[3] > 0
    floor = bpy.data.objects["Floor_radiosity"]
    mesh = floor.data
    n = len(mesh.polygons)
    assert n > 4 * 16                                   # far finer than the 4 × 4 input floor
    areas = np.array([p.area for p in mesh.polygons])
    assert areas.max() / areas.min() > 16               # several element sizes in one mesh
    # Edge use: boundary edges of the floor lie on its outline (x or y at 0 or 3); all others
    # are shared by two polygons. Input faces are welded on the outline only at corners, so
    # count per source face: an edge used once must lie on an input face's border.
    uses = {}
    for p in mesh.polygons:
        for key in p.edge_keys:
            uses[key] = uses.get(key, 0) + 1
    co = np.array([v.co[:] for v in mesh.vertices])
    single = [k for k, c in uses.items() if c == 1]
    border = 0.75   # the input floor is a 4 × 4 grid of 0.75 m quads
    on_grid = lambda x: abs(x / border - round(x / border)) < 1e-6
    for a, b in single:
        pa, pb = co[a], co[b]
        assert (on_grid(pa[0]) and on_grid(pb[0]) and abs(pa[0] - pb[0]) < 1e-9) or \
               (on_grid(pa[1]) and on_grid(pb[1]) and abs(pa[1] - pb[1]) < 1e-9), (pa, pb)
    assert max(uses.values()) <= 2
    values = corner_radiance(floor)
    assert np.isfinite(values).all() and values.max() > 0
