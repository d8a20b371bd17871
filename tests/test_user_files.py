"""Files as users make them (issue 31): each ends with the right light or one clear message,
the .blend as it was.

Each test builds its file the way a user would — the demo's own baked output opened again,
objects hidden with the eye icon, a white room — and saves and reopens it where a user would,
so that nothing of the session (the relight cache) carries the answer.
"""
import bpy
import numpy as np
import pytest

from conftest import corner_radiance, luminance

import radiosity_baker
from radiosity_baker.operators import demo


def _reopen(path):
    """Save the current file to ``path`` and open it again, as a user reopening a baked file."""
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    radiosity_baker.operators.api.forget_caches()
    bpy.ops.wm.open_mainfile(filepath=str(path))


def _radiance(names, attribute="Radiosity"):
    return {n: corner_radiance(bpy.data.objects[n], attribute) for n in names}


# --------------------------------------------------------------------------------------------
# 1. Re-baking a baked file
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("hookup", [True, False])
def test_a_baked_cornell_box_baked_again_gives_the_same_light(fresh_blend, tmp_path, hookup):
    """The demo's Cornell box baked with the display hookup (as `tools/run-demo --render`
    leaves it), saved, reopened and baked again: every surface's light as the first bake's
    (within 0.5 %), not the hookup's emission read as the material (the whole box white)."""
    objects = demo.cornell_scene(resolution=4)
    names = [o.name for o in objects]
    radiosity_baker.bake(material_hookup=hookup)
    first = _radiance(names)
    _reopen(tmp_path / "baked.blend")
    report = radiosity_baker.bake(material_hookup=hookup)
    assert not any("driven by nodes" in w for w in report.warnings), report.warnings
    for n in names:
        a, b = luminance(first[n]), luminance(_radiance([n])[n])
        assert abs(b.mean() / a.mean() - 1) < 0.005, (n, b.mean(), a.mean())
        assert np.abs(b - a).max() <= 0.005 * a.max() + 1e-9, n


@pytest.mark.parametrize("hookup", [True, False])
def test_a_lightmap_baked_room_baked_again_gives_the_same_lightmaps(fresh_blend, tmp_path,
                                                                    hookup):
    """The lightmap demo room, baked to lightmaps with or without their display materials,
    saved, reopened and baked again: the same lightmaps (within 0.5 %), not all-1.0 images
    from the display copies read as emitters."""
    import lightmap_oracle
    demo.lightmap_room_scene()
    options = dict(output="LIGHTMAP", lightmap_shared=True, lightmap_density=8.0,
                   material_hookup=hookup)
    first = lightmap_oracle.read_image(radiosity_baker.bake(**options).lightmaps[0]).copy()
    _reopen(tmp_path / "baked.blend")
    report = radiosity_baker.bake(**options)
    again = lightmap_oracle.read_image(report.lightmaps[0])
    assert again.shape == first.shape
    lit = luminance(first) > 0
    ratio = luminance(again)[lit].mean() / luminance(first)[lit].mean()
    assert abs(ratio - 1) < 0.005, ratio
    assert np.abs(luminance(again) - luminance(first)).max() <= 0.005 * luminance(first).max()


# --------------------------------------------------------------------------------------------
# 2. Objects hidden in the viewport
# --------------------------------------------------------------------------------------------

def _lit_room():
    """A closed room under a uniform sky, lit by a point lamp: without the ceiling the lamp's
    light leaves and the sky's comes in — the floor far from its closed-room light."""
    import scenes
    objects = scenes.room(resolution=4)
    scenes.add_light("POINT", (1.0, 1.0, 1.2), energy=200.0)
    demo.uniform_world(bpy.context.scene, strength=1.0)
    return objects


def _hide_ceiling(how):
    ceiling = bpy.data.objects["Ceiling"]
    layer = bpy.context.view_layer
    if how == "eye":
        ceiling.hide_set(True)
    elif how == "disable_in_viewports":
        ceiling.hide_viewport = True
    elif how in ("collection_monitor", "collection_eye"):
        coll = bpy.data.collections.new("Hidden ceiling")
        bpy.context.scene.collection.children.link(coll)
        coll.objects.link(ceiling)
        bpy.context.scene.collection.objects.unlink(ceiling)
        if how == "collection_monitor":
            coll.hide_viewport = True
        else:
            layer.layer_collection.children[coll.name].hide_viewport = True
    return ceiling


def _visibility_state(obj):
    layer = bpy.context.view_layer
    colls = [(c.name, c.hide_viewport, c.hide_render) for c in bpy.data.collections]
    layers = [(lc.name, lc.hide_viewport, lc.exclude) for lc in layer.layer_collection.children]
    return (obj.hide_get(), obj.hide_viewport, obj.hide_render, obj.select_get(), colls, layers)


@pytest.mark.parametrize("how", ["eye", "disable_in_viewports", "collection_monitor",
                                 "collection_eye"])
def test_a_ceiling_hidden_in_the_viewport_still_closes_the_room(fresh_blend, tmp_path, how):
    """Hiding the ceiling to look into a room must not open the room to the sky: Cycles
    renders hidden objects, so the bake keeps them (before: the floor 3.6× brighter), says so,
    writes the hidden ceiling's light too, and leaves every visibility flag as it was."""
    objects = _lit_room()
    names = [o.name for o in objects]
    radiosity_baker.bake()
    shown = _radiance(names)
    radiosity_baker.clear()
    ceiling = _hide_ceiling(how)
    _reopen(tmp_path / "hidden.blend")
    ceiling = bpy.data.objects["Ceiling"]
    before = _visibility_state(ceiling)
    report = radiosity_baker.bake()
    assert _visibility_state(ceiling) == before
    assert any("hidden in the viewport" in w for w in report.warnings), report.warnings
    hidden = _radiance(names)
    for n in names:
        ratio = luminance(hidden[n]).mean() / luminance(shown[n]).mean()
        assert abs(ratio - 1) < 1e-3, (n, ratio)   # (moved to a collection: another order)


def test_objects_disabled_in_renders_or_excluded_take_no_part(fresh_blend):
    """What Cycles does not render does not bake: a ceiling disabled in renders (camera icon)
    or in an excluded collection opens the room; no 'hidden' note for it."""
    objects = _lit_room()
    radiosity_baker.bake()
    closed = luminance(_radiance(["Floor"])["Floor"]).mean()
    radiosity_baker.clear()
    ceiling = bpy.data.objects["Ceiling"]
    ceiling.hide_render = True
    report = radiosity_baker.bake()
    open_sky = luminance(_radiance(["Floor"])["Floor"]).mean()
    assert abs(open_sky / closed - 1) > 0.2
    assert not any("hidden in the viewport" in w for w in report.warnings)
    assert "Ceiling" not in report.objects
    radiosity_baker.clear()
    ceiling.hide_render = False
    coll = bpy.data.collections.new("Excluded")
    bpy.context.scene.collection.children.link(coll)
    coll.objects.link(ceiling)
    bpy.context.scene.collection.objects.unlink(ceiling)
    bpy.context.view_layer.layer_collection.children["Excluded"].exclude = True
    radiosity_baker.bake()
    excluded = luminance(_radiance(["Floor"])["Floor"]).mean()
    assert abs(excluded / open_sky - 1) < 1e-6


# --------------------------------------------------------------------------------------------
# 3. White rooms
# --------------------------------------------------------------------------------------------

def _white_room(base):
    """A closed 4 × 3 × 2.5 m room of one Principled material of base colour ``base``, a
    point lamp under the ceiling — large enough that the default solver is ray gathering."""
    import scenes
    objects = scenes.room(size=(4.0, 3.0, 2.5), resolution=10)
    mat = bpy.data.materials.new("White paint")      # a new material: a Principled BSDF
    if mat.node_tree is None:                          # Blender 4.2
        mat.use_nodes = True
    bsdf = next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeBsdfPrincipled")
    bsdf.inputs["Base Color"].default_value = (base, base, base, 1.0)
    for o in objects:
        o.material_slots[0].material = mat
    scenes.add_light("POINT", (2.0, 1.5, 2.2), energy=100.0)
    return objects


@pytest.mark.parametrize("base", [1.0, 0.995, 0.95])
def test_a_white_room_converges_with_default_settings(fresh_blend, base):
    """A white room (base colour 1.0, clamped to 0.999): its light is the lamp's a thousand
    times over. The default bake converges — no limit, the answer within 1 % of Gauss-Seidel's
    and its energy books balanced (before: 88 % unshot at the sweep limit, walls at 0.21 of
    Gauss-Seidel's)."""
    objects = _white_room(base)
    names = [o.name for o in objects]
    report = radiosity_baker.bake()
    assert report.solver == "RAY_GATHER"
    assert not any("limit" in w for w in report.warnings), report.warnings
    assert report.unshot_fraction <= 0.01
    ours = {n: luminance(_radiance([n])[n]).mean() for n in names}
    energy = report.energy
    assert abs(energy["absorbed_w"] + energy["discretization_w"] - energy["emitted_w"]) \
        <= 0.01 * energy["emitted_w"], energy
    assert energy["discretization_w"] <= 0.03 * energy["emitted_w"], energy
    radiosity_baker.clear()
    reference = radiosity_baker.bake(solver="GAUSS_SEIDEL", matrix_budget_mb=4096)
    assert reference.solver == "GAUSS_SEIDEL"
    for n in names:
        theirs = luminance(_radiance([n])[n]).mean()
        assert abs(ours[n] / theirs - 1) < 0.01, (n, ours[n], theirs)


# --------------------------------------------------------------------------------------------
# 8. Clear
# --------------------------------------------------------------------------------------------

def _file_state():
    """What a user would see changed: every mesh's attributes and material slots, every
    material's nodes, the images and UV maps."""
    meshes = {m.name: (sorted(a.name for a in m.attributes), [s.name if s else None
                       for s in m.materials], sorted(u.name for u in m.uv_layers))
              for m in bpy.data.meshes}
    materials = {m.name: sorted(n.name for n in m.node_tree.nodes) if m.node_tree else None
                 for m in bpy.data.materials}
    objects = {o.name: [(s.link, s.material.name if s.material else None)
                        for s in o.material_slots] for o in bpy.data.objects}
    return meshes, materials, objects, sorted(i.name for i in bpy.data.images)


def test_clear_removes_what_every_bake_made(fresh_blend):
    """Bakes under two attribute names, with the display hookup, a lightmap on top, and an
    object without any material: Clear puts the file back as it was (before: only the last
    name went, and the next default bake refused — 'Radiosity' was not created by it)."""
    import scenes
    objects = scenes.room(resolution=2)
    scenes.add_light("POINT", (1.0, 1.0, 1.2), energy=100.0)
    bare = scenes.quad("Bare", [(0.5, 0.5, 0.3), (1.5, 0.5, 0.3), (1.5, 1.5, 0.3),
                                (0.5, 1.5, 0.3)], None)
    bare.data.materials.clear()
    before = _file_state()
    radiosity_baker.bake(material_hookup=True)
    radiosity_baker.bake(attribute_name="Second", material_hookup=True)
    mat = objects[0].material_slots[0].material
    assert mat.node_tree.nodes["RB_Attribute"].attribute_name == "Second"
    radiosity_baker.bake(output="LIGHTMAP", lightmap_density=4.0, material_hookup=True)
    assert _file_state() != before
    radiosity_baker.clear()
    assert _file_state() == before
    report = radiosity_baker.bake()            # the default name is free again
    assert "Floor" in report.objects


# --------------------------------------------------------------------------------------------
# 9. The command line refuses before it bakes; 12. the smaller things
# --------------------------------------------------------------------------------------------

def _cli(*args):
    import os
    import subprocess
    import sys
    cli = os.path.join(os.path.dirname(sys.executable), "radiosity-bake")
    return subprocess.run([cli, *map(str, args)], capture_output=True, text=True, timeout=600)


def _one_error(run, text):
    errors = [l for l in run.stderr.splitlines() if l.startswith("radiosity-bake: error:")]
    assert run.returncode == 1, run.stderr[-2000:]
    assert len(errors) == 1 and text in errors[0], run.stderr[-2000:]
    assert "Traceback" not in run.stderr


def test_cli_refuses_clearly_before_baking(fresh_blend, tmp_path):
    """A missing output folder, --render without a camera, an element size that needs terabytes
    (before: a MemoryError traceback), the same as an EXR lightmap bake (before: the output
    .blend written anyway): one error line each, exit 1, nothing written."""
    import scenes
    scenes.room(resolution=2)
    scenes.add_light("POINT", (1.0, 1.0, 1.2), energy=100.0)
    src = tmp_path / "room.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(src))
    out = tmp_path / "baked.blend"
    _one_error(_cli(src, "-o", tmp_path / "no such folder" / "baked.blend"), "does not exist")
    _one_error(_cli(src, "-o", out, "--render", tmp_path / "r.png"), "needs a camera")
    _one_error(_cli(src, "-o", out, "--element-size", "1e-5"), "raise the element size")
    _one_error(_cli(src, "-o", out, "--element-size", "1e-5", "--target", "lightmap",
                    "--lightmap-save", "exr"), "raise the element size")
    assert not out.exists() and not (tmp_path / "r.png").exists()


def test_cli_says_each_warning_once_and_counts_as_it_prints(fresh_blend, tmp_path):
    """A white material's clamp warning comes once on stderr (before: twice, once from the
    logger), and the report's JSON counts patches and elements as stdout does (before: both
    sides, twice the figure)."""
    import json
    import scenes
    objects = scenes.room(resolution=2, rho=1.0)
    scenes.add_light("POINT", (1.0, 1.0, 1.2), energy=100.0)
    src = tmp_path / "white.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(src))
    run = _cli(src, "-o", tmp_path / "o.blend", "--report", tmp_path / "r.json",
               "--preset", "preview")
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stderr.count("clamped to 0.999") == 1, run.stderr
    rep = json.loads((tmp_path / "r.json").read_text())
    summary = next(l for l in run.stdout.splitlines()
                   if l.startswith("radiosity-bake:") and " patches, " in l)
    assert f"{rep['patches']} patches, {rep['elements']} elements" in summary, summary


def test_negative_light_power_and_emission_are_refused_by_name(fresh_blend):
    """Negative power on a lamp said 'Nothing emits light'; negative emission strength was
    baked as none. Both now refuse, naming the light or material, the file untouched."""
    import scenes
    from radiosity_baker.core.errors import RadiosityError
    objects = scenes.room(resolution=2)
    lamp = scenes.add_light("POINT", (1.0, 1.0, 1.2), energy=-100.0)
    with pytest.raises(RadiosityError, match="'Point' have a negative power"):
        radiosity_baker.bake()
    lamp.data.energy = 100.0
    panel = scenes.quad("Panel", [(0.8, 0.8, 1.4), (1.2, 0.8, 1.4), (1.2, 1.2, 1.4),
                                  (0.8, 1.2, 1.4)],
                        demo.new_material("Dark glow", (0.0, 0.0, 0.0), emission=(1, 1, 1),
                                          strength=-5.0))
    with pytest.raises(RadiosityError, match="'Dark glow'.*negative"):
        radiosity_baker.bake()
    assert all("Radiosity" not in o.data.attributes for o in objects + [panel])


# --------------------------------------------------------------------------------------------
# 7. Jobs that end badly
# --------------------------------------------------------------------------------------------

def _attributes():
    return {o.name: sorted(a.name for a in o.data.attributes)
            for o in bpy.data.objects if o.type == "MESH"}


def _running_job(**options):
    """A room with a box under a lamp, and a job on it stepped into its solve with a preview
    written; (job, every mesh's attributes before the job)."""
    import scenes
    from radiosity_baker.operators.api import BakeJob
    objects = scenes.room(resolution=4)
    scenes.add_light("POINT", (1.0, 1.0, 1.2), energy=100.0)
    scenes.box("Box", (0.6, 0.6, 0.0), (1.0, 1.0, 0.4), objects[0].material_slots[0].material)
    before = _attributes()
    job = BakeJob(bpy.context.scene, **options)
    while job.unshot_fraction is None:
        assert job.step(0.01)
    assert job.preview()
    return job, before


@pytest.mark.parametrize("end", ["preview_then_cancel", "finish"])
def test_an_object_deleted_during_a_bake(fresh_blend, end):
    """A script deletes an object while a modal bake runs (before: preview() and cancel()
    raised ReferenceError, the job stayed RUNNING). Cancelled: the rest of the file is as
    before; finished: the others get their light, the report names the deleted one."""
    job, before = _running_job()
    floor = bpy.data.objects["Floor"]
    del before["Box"]
    bpy.data.objects.remove(bpy.data.objects["Box"])
    if end == "finish":
        report = job.finish()
        assert job.state == "FINISHED"
        assert any("'Box' was deleted during the bake" in w for w in report.warnings)
        assert "Radiosity" in floor.data.color_attributes
        return
    job.preview()
    job.cancel()
    assert job.state == "CANCELLED"
    assert _attributes() == before


def test_an_abandoned_job_is_freed_at_once_and_blocks_no_other(fresh_blend):
    """A job dropped mid-solve (a script that gave up on it) is freed when its last reference
    goes, not left for the cycle collector (which once ran in the next job's worker thread and
    waited there on the abandoned job's: a deadlock); the next job then bakes."""
    import faulthandler
    import gc
    import weakref
    job, _ = _running_job()
    gone = weakref.ref(job)
    gc.disable()
    try:
        del job
        assert gone() is None
    finally:
        gc.enable()
    faulthandler.dump_traceback_later(300, exit=True)     # a hang fails, not blocks, the run
    try:
        radiosity_baker.clear()
        report = radiosity_baker.bake()
    finally:
        faulthandler.cancel_dump_traceback_later()
    assert "Floor" in report.objects


# --------------------------------------------------------------------------------------------
# 4. Odd scales: a lamp over one huge face
# --------------------------------------------------------------------------------------------

def test_a_lamp_over_one_huge_face_is_not_silently_black(fresh_blend):
    """A 10 km ground plane of one quad under a small lamp: its four corners, 7 km from the
    lamp, are rightly dark, so the colour attribute shows the plane black (before: with no word
    why). The report says so and what to do; a lightmap of it shows the spot, with no such
    warning."""
    import scenes
    g = 5000.0
    ground = scenes.quad("Ground", [(-g, -g, 0), (g, -g, 0), (g, g, 0), (-g, g, 0)],
                         demo.new_material("Grass", (0.5, 0.5, 0.5)))
    scenes.add_light("POINT", (0.0, 0.0, 1.0), energy=10.0)
    report = radiosity_baker.bake()
    assert luminance(corner_radiance(ground)).max() < 1e-6
    assert any("'Ground': light falls inside faces far larger" in w for w in report.warnings), \
        report.warnings
    radiosity_baker.clear()
    report = radiosity_baker.bake(output="LIGHTMAP", lightmap_density=0.05)
    assert not any("light falls inside" in w for w in report.warnings), report.warnings


# --------------------------------------------------------------------------------------------
# 6. Glazing
# --------------------------------------------------------------------------------------------

def _skylight_room():
    """A 2 × 2 × 1.5 m room with an 80 cm skylight, under a uniform sky (no sun)."""
    import scenes
    objects = scenes.room(size=(2.0, 2.0, 1.5), resolution=4, window=(0.6, 1.4, 0.6, 1.4))
    demo.uniform_world(bpy.context.scene, strength=1.0)
    return objects


def _glass_material(kind, ior=1.5):
    mat = bpy.data.materials.new(kind)
    if mat.node_tree is None:
        mat.use_nodes = True
    tree = mat.node_tree
    tree.nodes.clear()
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    if kind == "Glass BSDF":
        node = tree.nodes.new("ShaderNodeBsdfGlass")
        node.inputs["Color"].default_value = (1, 1, 1, 1)
        node.inputs["Roughness"].default_value = 0.0
    else:
        node = tree.nodes.new("ShaderNodeBsdfPrincipled")
        node.inputs["Base Color"].default_value = (1, 1, 1, 1)
        node.inputs["Transmission Weight"].default_value = 1.0
        node.inputs["Roughness"].default_value = 0.0
    node.inputs["IOR"].default_value = ior
    tree.links.new(node.outputs[0], out.inputs["Surface"])
    return mat


def test_thin_glass_transmittance_is_fresnel():
    """A ray through a sheet of glass keeps (1 − R)/(1 + R) (0.923 at normal incidence for
    n = 1.5), through a closed pane 1 − R per face (0.9216), less at grazing angles."""
    from radiosity_baker.core.glass import Glass, GlassCaster
    tri = np.array([[(-1, -1, 0), (1, -1, 0), (1, 1, 0)], [(-1, -1, 0), (1, 1, 0), (-1, 1, 0)]],
                   float)
    for sheet, normal in ((True, (1 - 0.04) / (1 + 0.04)), (False, 0.96 ** 2)):
        glass = GlassCaster(Glass(tri, np.ones((2, 3)), np.full(2, 1.5), np.full(2, sheet)))
        if sheet:
            T = glass.transmittance(np.array([[0, 0, -1.0]]), np.array([[0, 0, 1.0]]))
        else:          # a closed pane: its two faces
            box = np.concatenate([tri, tri + [0, 0, 0.004]])
            glass = GlassCaster(Glass(box, np.ones((4, 3)), np.full(4, 1.5), np.zeros(4, bool)))
            T = glass.transmittance(np.array([[0, 0, -1.0]]), np.array([[0, 0, 1.0]]))
        assert np.allclose(T, normal, atol=1e-3), (sheet, T)
    glass = GlassCaster(Glass(tri, np.ones((2, 3)), np.full(2, 1.5), np.ones(2, bool)))
    grazing = glass.transmittance(np.array([[-0.9, 0, -0.1]]), np.array([[0.9, 0, 0.1]]))
    assert grazing.max() < 0.5
    assert np.allclose(glass.transmittance(np.array([[0, 0, 1.0]]), np.array([[0, 0, 2.0]])), 1)


@pytest.mark.parametrize("kind", ["Glass BSDF", "Principled transmission"])
def test_a_glazed_skylight_passes_daylight_less_its_fresnel_loss(fresh_blend, kind):
    """A clear pane in the skylight (a single plane): the floor gets the open skylight's light
    less the pane's Fresnel loss — 8 % at normal incidence, more for the sky's slanting light:
    0.85–0.93 of the open skylight (before: a Glass BSDF read as opaque grey, the floor 0.17×;
    a Principled transmission pane as nothing at all, 1.0×)."""
    import scenes
    objects = _skylight_room()
    radiosity_baker.bake()
    open_floor = luminance(_radiance(["Floor"])["Floor"]).mean()
    radiosity_baker.clear()
    scenes.quad("Pane", [(0.6, 0.6, 1.5), (1.4, 0.6, 1.5), (1.4, 1.4, 1.5), (0.6, 1.4, 1.5)],
                _glass_material(kind))
    report = radiosity_baker.bake()
    assert "Pane" not in report.objects
    ratio = luminance(_radiance(["Floor"])["Floor"]).mean() / open_floor
    assert 0.85 <= ratio <= 0.93, ratio


@pytest.mark.cycles
def test_a_glazed_skylight_against_cycles(fresh_blend):
    """The skylight glazed with a 4 mm Glass BSDF pane (a closed box), against Cycles with
    Filter Glossy off (on, it roughens the glass for paths from a diffuse surface: the floor
    then reads 0.58 of the open skylight). The floor within 4 % of Cycles, the walls within
    7 %: what the pane reflects back into the room (its inner face, 4–8 %) is not modelled —
    light that leaves through a pane is gone — which the walls and most of all the ceiling,
    lit by the room's own light, show (the ceiling 19 % under)."""
    import scenes
    import cycles_oracle
    objects = _skylight_room()
    scenes.box("Pane", (0.6, 0.6, 1.490), (1.4, 1.4, 1.494), _glass_material("Glass BSDF"))
    radiosity_baker.bake()
    bpy.context.scene.cycles.blur_glossy = 0.0
    refs = [cycles_oracle.bake_corner_radiance(objects, samples=512, seed=s) for s in (0, 1)]
    ratios = {o.name: luminance(corner_radiance(o)).mean()
              / np.mean([luminance(r[o.name]).mean() for r in refs]) for o in objects}
    print("glazed skylight vs Cycles:", {k: round(v, 3) for k, v in ratios.items()})
    assert abs(ratios["Floor"] - 1) <= 0.04, ratios
    assert all(abs(ratios[w] - 1) <= 0.07 for w in ("Front", "Back", "Left", "Right")), ratios
