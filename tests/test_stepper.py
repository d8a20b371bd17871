"""The bake stepper (operators.api.BakeJob) that the modal operator drives from a timer and
tests and headless runs drive directly: cancel, live preview, equality with a one-shot bake,
convergence of its partial results, the modal operator's event handling, presets."""
import types

import bpy
import numpy as np
import pytest

from conftest import corner_radiance, full_state_hash, relative_rmse
from radiosity_baker.core.settings import PRESETS, preset_settings
from radiosity_baker.operators import api
from radiosity_baker.operators.bake import RADIOSITY_OT_bake
from radiosity_baker.operators.demo import cornell_scene

#: A quick Cornell box bake.
FAST = dict(unshot_threshold=0.02, max_depth=2)


def _cornell_with_user_data():
    """The Cornell box at 4 × 4 quads per wall with user data a bake must not touch: a UV map,
    a painted colour attribute, an image — and an earlier bake's attribute, which a live
    preview overwrites."""
    objects = cornell_scene(resolution=4)
    floor = bpy.data.objects["Floor"]
    floor.data.uv_layers.new(name="UVMap")
    paint = floor.data.color_attributes.new("Paint", "FLOAT_COLOR", "CORNER")
    paint.data.foreach_set("color", np.linspace(0, 1, 4 * len(paint.data), dtype=np.float32))
    img = bpy.data.images.new("Albedo", 8, 8, float_buffer=True)
    img.pixels.foreach_set(np.linspace(0, 1, 8 * 8 * 4, dtype=np.float32))
    import radiosity_baker
    radiosity_baker.bake(**FAST)
    floor.data.color_attributes.active_color = paint       # the user looks at their paint again
    return objects


@pytest.mark.parametrize("output", ["ATTRIBUTE", "LIGHTMAP", "BOTH"])
def test_cancel_midway_leaves_every_mesh_attribute_material_and_image(fresh_blend, output):
    _cornell_with_user_data()
    before = full_state_hash()
    job = api.BakeJob(None, output=output, lightmap_density=64, **FAST)
    previews = 0
    while (previews < 3 or job.unshot_fraction is None) and job.step():
        previews += job.preview()
    assert job.state == "RUNNING" and job.unshot_fraction > 0.02    # mid-way through the solve
    assert full_state_hash() != before        # the preview did write into the scene
    job.cancel()
    assert job.state == "CANCELLED"
    assert full_state_hash() == before
    assert not job.step()                     # a cancelled job does nothing more


def test_cancel_can_keep_the_partial_result(fresh_blend):
    objects = cornell_scene(resolution=4)
    job = api.BakeJob(None, **FAST)
    while job.step() and (job.unshot_fraction is None or job.fraction < 0.6):
        pass
    partial = job.partial()
    report = job.cancel(keep_partial=True)
    assert report is not None and "partial result was kept" in report.warnings[-1]
    assert set(report.objects) == {o.name for o in objects}
    floor = bpy.data.objects["Floor"]
    k = list(partial.scene.geometry.object_names).index("Floor")
    sel = np.flatnonzero(partial.scene.geometry.face_object == k)
    loops = partial.scene.geometry.face_loops[sel]
    ok = loops >= 0
    got = corner_radiance(floor)[loops[ok]]
    assert np.allclose(got, partial.corner_radiance[sel][ok], rtol=1e-6, atol=1e-7)
    assert bpy.context.scene.radiosity.last_report


@pytest.mark.parametrize("output", ["ATTRIBUTE", "LIGHTMAP"])
def test_stepped_to_the_end_equals_a_one_shot_bake(fresh_blend, output):
    import radiosity_baker
    objects = cornell_scene(resolution=4)
    job = api.BakeJob(None, output=output, lightmap_density=64, **FAST)
    fractions = []
    while job.step():
        job.preview()                          # previews must not change the result
        fractions.append(job.fraction)
    stepped = job.finish()
    assert job.state == "FINISHED" and len(fractions) > 10
    assert all(b >= a for a, b in zip(fractions, fractions[1:]))
    if output == "ATTRIBUTE":
        values = {o.name: corner_radiance(o) for o in objects}
    else:
        values = {n: np.array(bpy.data.images[n].pixels[:]) for n in stepped.lightmaps}
        assert "Radiosity Preview" not in bpy.data.objects["Floor"].data.color_attributes
    radiosity_baker.clear()
    one_shot = radiosity_baker.bake(output=output, lightmap_density=64, **FAST)
    assert (stepped.shots, stepped.elements, stepped.rays) == \
        (one_shot.shots, one_shot.elements, one_shot.rays)
    for name, v in values.items():
        now = (corner_radiance(bpy.data.objects[name]) if output == "ATTRIBUTE"
               else np.array(bpy.data.images[name].pixels[:]))
        assert np.array_equal(now, v), name


@pytest.mark.parametrize("overshoot", [False, True])
def test_partial_results_converge_monotonically_in_unshot_energy(fresh_blend, overshoot):
    cornell_scene(resolution=4)
    job = api.BakeJob(None, solver="PROGRESSIVE", overshoot=overshoot, unshot_threshold=0.01,
                      max_depth=1)
    unshot, shown = [], []
    while job.step():
        p = job.partial()
        if p is not None:
            unshot.append(p.unshot_fraction)
            shown.append(p.corner_radiance.copy())
    job.finish()
    final = job.result.corner_radiance
    u = np.array(unshot)
    assert len(u) > 20 and u[0] > 0.3 and u[-1] <= 0.01
    if overshoot:
        # Overshooting shoots light a patch is only expected to receive, so the unsigned unshot
        # power may rise a little for a step (measured: 1.5 %) before the received light
        # cancels it: never above 3 % over the lowest reached so far.
        assert (u[1:] <= 1.03 * np.minimum.accumulate(u)[:-1]).all()
    else:
        assert (np.diff(u) <= 1e-12).all()    # plain shooting: never up
    # What the viewport shows approaches the final result (ambient term included).
    err = [relative_rmse(s.reshape(-1, 3), final.reshape(-1, 3)) for s in shown]
    assert err[-1] < 0.02 and err[-1] < 0.5 * err[0]


# -- the modal operator's event handling ----------------------------------------------------
# Background mode never calls modal() (Blender's event loop does not run), so these tests call
# the operator's modal() with Blender's real context, window manager, timer and 3D views, and
# a stand-in for the event; invoke() is replaced by the same set-up it does.

def _modal_operator(context, keep=False, live=True):
    op = types.SimpleNamespace(reports=[])
    op.report = lambda kind, text: op.reports.append((set(kind), text))
    for name in ("modal", "cancel", "_end", "_status", "_restore_shading", "_show_preview",
                 "_redraw", "_finished"):
        setattr(op, name, types.MethodType(getattr(RADIOSITY_OT_bake, name), op))
    props = context.scene.radiosity
    from radiosity_baker.addon.properties import setting_props
    op._values = {n: getattr(props, n) for n in setting_props()}
    op._job = api.BakeJob(None, **FAST)
    op._live, op._keep, op._shading, op._last_preview = live, keep, {}, 0.0
    op._timer = context.window_manager.event_timer_add(0.02, window=context.window)
    context.window_manager.progress_begin(0, 100)
    return op


def _event(op, kind):
    # Only what bpy.types.Event has (it has no 'timer').
    return types.SimpleNamespace(type=kind, value="PRESS")


def _solid_views(context):
    views = [a.spaces.active for a in context.screen.areas if a.type == "VIEW_3D"]
    for v in views:
        v.shading.type = "SOLID"
        v.shading.color_type = "MATERIAL"
    return views


def test_modal_bake_previews_live_and_esc_leaves_the_scene_as_before(fresh_blend):
    import radiosity_baker.operators.bake as bake_ops
    context = bpy.context
    _cornell_with_user_data()
    views = _solid_views(context)
    assert views, "the factory screen has a 3D view"
    before = full_state_hash()
    op = _modal_operator(context)
    bake_ops._PREVIEW_EVERY = 0.0
    try:
        shown = False
        while op._job.fraction < 0.5:
            assert op.modal(context, _event(op, "TIMER")) == {"RUNNING_MODAL"}
            shown |= all(v.shading.color_type == "VERTEX" for v in views)
        assert shown and full_state_hash() != before
        assert op.modal(context, _event(op, "MIDDLEMOUSE")) == {"PASS_THROUGH"}   # navigation
        assert op.modal(context, _event(op, "TIMER1")) == {"PASS_THROUGH"}        # smooth view
        assert op.modal(context, _event(op, "X")) == {"RUNNING_MODAL"}            # edits wait
        assert op.modal(context, _event(op, "ESC")) == {"CANCELLED"}
    finally:
        bake_ops._PREVIEW_EVERY = 0.5
    assert full_state_hash() == before
    assert all(v.shading.color_type == "MATERIAL" for v in views)
    assert op._timer is None and "cancelled" in op.reports[-1][1]


def test_modal_bake_runs_to_the_end_like_a_one_shot_bake(fresh_blend):
    import radiosity_baker
    context = bpy.context
    objects = cornell_scene(resolution=4)
    _solid_views(context)
    op = _modal_operator(context)
    ticks = 0
    while True:
        state = op.modal(context, _event(op, "TIMER"))
        ticks += 1
        if state != {"RUNNING_MODAL"}:
            break
    assert state == {"FINISHED"} and ticks > 3
    assert any("INFO" in kind and "object(s)" in text for kind, text in op.reports)
    values = {o.name: corner_radiance(o) for o in objects}
    radiosity_baker.clear()
    radiosity_baker.bake(**FAST)
    for o in objects:
        assert np.array_equal(corner_radiance(o), values[o.name])


def test_modal_esc_keeping_the_partial_result_is_a_finished_operation(fresh_blend):
    context = bpy.context
    cornell_scene(resolution=4)
    op = _modal_operator(context, keep=True)
    while op._job.unshot_fraction is None:
        op.modal(context, _event(op, "TIMER"))
    assert op.modal(context, _event(op, "ESC")) == {"FINISHED"}    # one undo step
    assert "Radiosity" in bpy.data.objects["Floor"].data.color_attributes
    assert "partial" in op.reports[-1][1]


def test_modal_bake_stopped_by_blender_puts_the_scene_back(fresh_blend):
    # Blender calls the operator's cancel() when it ends a modal operator itself (a file is
    # loaded, the window closes).
    context = bpy.context
    _cornell_with_user_data()
    before = full_state_hash()
    op = _modal_operator(context)
    while op._job.unshot_fraction is None:
        op.modal(context, _event(op, "TIMER"))
    op._job.preview()
    assert full_state_hash() != before
    op.cancel(context)
    assert full_state_hash() == before and op._timer is None and op._job.state == "CANCELLED"


def test_operator_in_background_bakes_synchronously_printing_progress(fresh_blend, capfd):
    cornell_scene(resolution=4)
    assert bpy.ops.radiosity.bake("INVOKE_DEFAULT", unshot_threshold=2.0) == {"FINISHED"}
    out = capfd.readouterr().out
    lines = [l for l in out.splitlines() if l.startswith("Radiosity")]
    assert len(lines) >= 2 and lines[-1].startswith("Radiosity done:")
    assert "Radiosity" in bpy.data.objects["Floor"].data.color_attributes


def test_cancel_of_a_first_bake_leaves_no_attribute_names_behind(fresh_blend):
    # Meshes without colour attributes before the bake: Blender 5 keeps a removed attribute's
    # name as the active one unless it is put back by name.
    cornell_scene(resolution=4)
    before = full_state_hash()
    for output in ("ATTRIBUTE", "LIGHTMAP"):
        job = api.BakeJob(None, output=output, lightmap_density=64, **FAST)
        while (job.unshot_fraction is None or not job.preview()) and job.step():
            pass
        assert "Radiosity" in bpy.data.objects["Floor"].data.color_attributes or output != "ATTRIBUTE"
        job.cancel()
        assert full_state_hash() == before, output
        attrs = bpy.data.objects["Floor"].data.color_attributes
        assert not attrs.active_color_name and not attrs.default_color_name


def test_a_first_bake_then_clear_leaves_no_attribute_names_behind(fresh_blend):
    import radiosity_baker
    cornell_scene(resolution=4)
    before = full_state_hash()
    radiosity_baker.bake(**FAST)
    radiosity_baker.clear()
    assert full_state_hash() == before


def test_preview_leaves_a_non_colour_attribute_of_that_name_alone(fresh_blend):
    import radiosity_baker
    cornell_scene(resolution=4)
    radiosity_baker.bake(**FAST)
    floor = bpy.data.objects["Floor"].data
    floor.color_attributes.remove(floor.color_attributes["Radiosity"])
    floor.attributes.new("Radiosity", "FLOAT", "FACE")      # ours by the tag, now a float
    before = full_state_hash()
    job = api.BakeJob(None, **FAST)
    while job.unshot_fraction is None and job.step():
        pass
    assert not job.preview()
    job.cancel()
    assert full_state_hash() == before


def test_job_states(fresh_blend):
    cornell_scene(resolution=4)
    job = api.BakeJob(None, **FAST)
    while job.unshot_fraction is None and job.step():
        pass
    job.cancel()
    assert not job.preview() and job.partial() is None      # nothing after a cancel
    assert job.cancel(keep_partial=True) is None
    with pytest.raises(RuntimeError, match="cancelled"):
        job.finish()
    # A progress callback may cancel the job: step() then stops cleanly.
    holder = {}

    def progress(fraction, message):
        if fraction > 0.1:
            holder["job"].cancel()

    holder["job"] = job = api.BakeJob(None, progress=progress, **FAST)
    while job.step():
        pass
    assert job.state == "CANCELLED"


def test_one_modal_bake_at_a_time(fresh_blend):
    import radiosity_baker.operators.bake as bake_ops
    cornell_scene(resolution=4)
    assert bpy.ops.radiosity.bake.poll()
    bake_ops._running = True
    try:
        assert not bpy.ops.radiosity.bake.poll()
    finally:
        bake_ops._running = False


# -- presets ----------------------------------------------------------------------------------

@pytest.mark.parametrize("name", list(PRESETS))
def test_presets_set_the_scene_settings_and_keep_element_size(fresh_blend, name):
    from radiosity_baker.addon.properties import core_settings, setting_props
    props = bpy.context.scene.radiosity
    props.element_size = 0.2
    props.output = "LIGHTMAP"
    assert bpy.ops.radiosity.preset(preset=name) == {"FINISHED"}
    settings = core_settings({n: getattr(props, n) for n in setting_props()})
    expected = preset_settings(name)
    for key in PRESETS[name][2]:
        assert getattr(settings, key) == pytest.approx(getattr(expected, key)), key
    assert props.element_size == pytest.approx(0.2) and props.output == "LIGHTMAP"


def test_presets_order_quality():
    s = [preset_settings(n) for n in ("PREVIEW", "MEDIUM", "HIGH", "PRODUCTION")]
    for a, b in zip(s, s[1:]):
        assert b.unshot_threshold < a.unshot_threshold and b.max_depth > a.max_depth
        assert b.light_samples >= a.light_samples and b.lightmap_density > a.lightmap_density
    settings, _ = api.split_options(dict(preset="HIGH", light_samples=7))
    assert settings.light_samples == 7 and settings.max_depth == preset_settings("HIGH").max_depth
    with pytest.raises(Exception, match="Unknown preset"):
        api.split_options(dict(preset="ULTRA"))
