"""The panels as Blender would lay them out: every panel class the add-on registers (Properties ›
Render and the 3D View sidebar) is drawn into tests/layout_recorder.py's stand-in for UILayout,
in several states, with and without a bake report from a real (quick) bake of the Cornell box."""
import json
import re

import pytest

bpy = pytest.importorskip("bpy")

import radiosity_baker  # noqa: E402
from layout_recorder import Label, Layout, Operator, Prop, record_panel  # noqa: E402

#: Settings states the panels are drawn in: name → scene.radiosity values.
STATES = {
    "attribute": {"output": "ATTRIBUTE"},
    "lightmap": {"output": "LIGHTMAP"},
    "both": {"output": "BOTH"},
    "refined_copy": {"output": "REFINED_COPY"},
    "hemicube": {"form_factor_method": "HEMICUBE"},
    "gauss_seidel": {"solver": "GAUSS_SEIDEL"},
    "progressive": {"solver": "PROGRESSIVE"},
}
#: Warnings for a report that has more than the panel shows.
WARNINGS = [f"Object 'Wall.{k:03d}': 2 zero-area faces skipped" for k in range(7)]


@pytest.fixture(scope="module")
def cornell_report():
    """The last_report JSON of a real quick bake of the Cornell box (baked once per module)."""
    from radiosity_baker.operators import demo
    bpy.ops.wm.read_factory_settings(use_empty=True)
    radiosity_baker.register()
    try:
        demo.cornell_scene()
        radiosity_baker.bake(bpy.context.scene, unshot_threshold=0.05, max_depth=1)
        text = bpy.context.scene.radiosity.last_report
    finally:
        radiosity_baker.unregister()
    assert text
    return text


def _with_warnings(report_json, warnings):
    rep = json.loads(report_json)
    rep["warnings"] = list(warnings)
    return json.dumps(rep)


def _panel_classes():
    from radiosity_baker.addon import panels
    return panels.classes


def draw_all(scene, state=None, report=""):
    """{panel bl_idname: recorded root layout} of every registered panel, after setting the
    scene's settings to ``state`` and its last report to ``report``."""
    props = scene.radiosity
    for key, value in (state or {}).items():
        setattr(props, key, value)
    props.last_report = report
    drawn = {}
    for cls in _panel_classes():
        assert cls.bl_idname in dir(bpy.types), f"{cls.bl_idname} is not registered"
        root = record_panel(getattr(bpy.types, cls.bl_idname), bpy.context)
        assert root is not None, f"{cls.bl_idname}: poll hid the panel"
        drawn[cls.bl_idname] = root
    return drawn


def _words(text):
    return set(re.findall(r"[a-z0-9]+", text.lower()))


def _report_box(drawn, place="RADIOSITY_PT_render"):
    boxes = list(drawn[place].walk(Layout))
    boxes = [b for b in boxes if b.kind == "box"]
    assert len(boxes) <= 1, drawn[place].dump()
    return boxes[0] if boxes else None


REPORTS = ("none", "cornell", "warnings")


@pytest.fixture
def report_for(cornell_report):
    return {"none": "", "cornell": cornell_report,
            "warnings": _with_warnings(cornell_report, WARNINGS)}


@pytest.mark.parametrize("report", REPORTS)
@pytest.mark.parametrize("state", list(STATES))
def test_panels_draw_real_properties_and_operators(fresh_blend, state, report, report_for):
    scene = fresh_blend
    drawn = draw_all(scene, STATES[state], report_for[report])
    names = {p.identifier for p in scene.radiosity.bl_rna.properties}
    for idname, root in drawn.items():
        for item in root.walk(Prop):
            assert item.data == scene.radiosity, f"{idname}: {item.name} is not a scene setting"
            assert item.found and item.name in names, f"{idname}: no property {item.name!r}"
            assert item.use_property_split, f"{idname}: {item.name} drawn without the split"
            assert item.name != "last_report", f"{idname}: the report's JSON is drawn as a field"
        for op in root.walk(Operator):
            assert op.registered, f"{idname}: unknown operator {op.idname}"
            assert op.description.strip(), f"{idname}: {op.idname} has no docstring (tooltip)"
            assert op.label or op.icon != "NONE", f"{idname}: {op.idname} has neither text nor icon"


def test_every_setting_has_a_tooltip_that_says_more_than_its_name(fresh_blend):
    from radiosity_baker.addon.properties import setting_props
    rna = fresh_blend.radiosity.bl_rna.properties
    for name in [*setting_props(), "live_preview", "keep_partial"]:
        prop = rna[name]
        desc = prop.description.strip()
        assert desc, f"{name} ({prop.name!r}) has no description"
        assert not _words(desc) <= _words(prop.name), \
            f"{name}: the tooltip {desc!r} only repeats the name {prop.name!r}"
        if prop.type == "ENUM":
            for item in prop.enum_items:
                assert item.description.strip(), f"{name}: enum item {item.identifier} has no description"
                assert not _words(item.description) <= _words(item.name), \
                    f"{name}: {item.identifier}'s tooltip only repeats its name"


def test_every_setting_appears_in_some_panel_in_both_places(fresh_blend, cornell_report):
    from radiosity_baker.addon.properties import setting_props
    wanted = set(setting_props()) | {"live_preview", "keep_partial"}
    for place in ("RADIOSITY_PT_render", "RADIOSITY_PT_sidebar"):
        seen = set()
        for state in STATES.values():
            for idname, root in draw_all(fresh_blend, state, cornell_report).items():
                if idname.startswith(place):
                    seen |= {p.name for p in root.walk(Prop)}
        assert wanted <= seen, f"{place}: settings in no panel: {sorted(wanted - seen)}"


def test_both_places_draw_the_same_panels(fresh_blend, cornell_report):
    for state in ("attribute", "lightmap"):
        drawn = draw_all(fresh_blend, STATES[state], cornell_report)
        render = {k[len("RADIOSITY_PT_render"):]: v.dump() for k, v in drawn.items()
                  if k.startswith("RADIOSITY_PT_render")}
        sidebar = {k[len("RADIOSITY_PT_sidebar"):]: v.dump() for k, v in drawn.items()
                   if k.startswith("RADIOSITY_PT_sidebar")}
        assert render == sidebar and set(render) == {"", "_quality", "_lightmap", "_solver"}


def test_bake_relight_clear_and_the_four_preset_buttons(fresh_blend):
    from radiosity_baker.core.settings import PRESETS
    drawn = draw_all(fresh_blend)
    for place in ("RADIOSITY_PT_render", "RADIOSITY_PT_sidebar"):
        ops = list(drawn[place].walk(Operator))
        assert [o.idname for o in ops[:3]] == ["radiosity.bake", "radiosity.relight",
                                               "radiosity.clear"]
        assert ops[0].label == "Bake Radiosity" and ops[0].icon != "NONE"
        # Icons only: the tooltips say what they do.
        assert ops[1].label == "" and ops[1].icon == "FILE_REFRESH"
        assert ops[2].label == "" and ops[2].icon == "X"
        assert "colours" in bpy.types.RADIOSITY_OT_relight.__doc__
        presets = [o for o in ops if o.idname == "radiosity.preset"]
        assert [o.properties.values.get("preset") for o in presets] == list(PRESETS)
        assert [o.label for o in presets] == [label for label, _, _ in PRESETS.values()]
        assert len({id(o.parent) for o in presets}) == 1, "the presets are not in one row"
        for o in presets:   # the dynamic tooltip of each preset button
            tip = bpy.types.RADIOSITY_OT_preset.description(bpy.context, o.properties)
            assert tip.startswith(o.label + ":") and len(tip) > len(o.label) + 10


def test_conditional_settings_and_greyed_lightmap_panel(fresh_blend):
    def shown(drawn, suffix=""):
        return {p.name: p for p in drawn["RADIOSITY_PT_render" + suffix].walk(Prop)}

    attribute = draw_all(fresh_blend, STATES["attribute"])
    assert "attribute_name" in shown(attribute) and "lightmap_density" not in shown(attribute)
    assert not any(p.active for p in shown(attribute, "_lightmap").values())
    lightmap = draw_all(fresh_blend, STATES["lightmap"])
    assert "attribute_name" not in shown(lightmap) and "lightmap_density" in shown(lightmap)
    assert all(p.active for p in shown(lightmap, "_lightmap").values())
    both = draw_all(fresh_blend, STATES["both"])
    assert {"attribute_name", "lightmap_density"} <= set(shown(both))
    assert "hemicube_resolution" not in shown(draw_all(fresh_blend, {"form_factor_method": "HYBRID"}), "_quality")
    assert "hemicube_resolution" in shown(draw_all(fresh_blend, STATES["hemicube"]), "_quality")
    assert "matrix_budget_mb" in shown(draw_all(fresh_blend, STATES["gauss_seidel"]), "_solver")
    assert "matrix_budget_mb" not in shown(draw_all(fresh_blend, STATES["progressive"]), "_solver")


def test_values_are_shown_as_blender_shows_them(fresh_blend):
    props = fresh_blend.radiosity
    props.element_size, props.unshot_threshold = 0.25, 1.0
    main = {p.name: p for p in draw_all(fresh_blend)["RADIOSITY_PT_render"].walk(Prop)}
    assert main["element_size"].display == "0.25 m" and main["element_size"].unit == "LENGTH"
    assert main["unshot_threshold"].display == "1.00%"
    assert main["output"].display == "Color Attribute"
    assert [i[0] for i in main["output"].enum_items] == ["ATTRIBUTE", "REFINED_COPY", "LIGHTMAP", "BOTH"]
    assert main["material_hookup"].display is None and main["material_hookup"].value is False
    live = main["live_preview"]
    assert live.heading == "While Baking"     # a checkbox leaves the label column to the heading


def test_no_report_no_box(fresh_blend):
    assert _report_box(draw_all(fresh_blend)) is None


def test_report_box_shows_time_elements_and_error(fresh_blend, cornell_report):
    rep = json.loads(cornell_report)
    for place in ("RADIOSITY_PT_render", "RADIOSITY_PT_sidebar"):
        box = _report_box(draw_all(fresh_blend, report=cornell_report), place)
        assert box is not None
        lines = [label.text for label in box.walk(Label)]
        text = "\n".join(lines)
        assert f"{rep['total_seconds']:.2f} s" in lines[0], text
        assert f"{rep['elements']} elements" in text
        # (The default solver on the Cornell box: ray gathering, whose steps are sweeps.)
        assert rep["solver"] == "RAY_GATHER"
        assert f"{rep['iterations']} Ray-Gather sweeps" in text and "M rays" in text
        assert f"Error estimate ≤ {rep['error_estimate']:.2%}" in text
        assert 2 <= len(lines) <= 4, text                     # compact
        assert not [label for label in box.walk(Label) if label.icon == "ERROR"]


def test_report_box_shows_a_few_warnings_and_counts_the_rest(fresh_blend, cornell_report):
    box = _report_box(draw_all(fresh_blend, report=_with_warnings(cornell_report, WARNINGS)))
    labels = list(box.walk(Label))
    warned = [label.text for label in labels if label.icon == "ERROR"]
    assert warned == WARNINGS[:4]
    assert f"{len(WARNINGS) - 4} more warning" in labels[-1].text
    assert len(labels) <= 8
    box = _report_box(draw_all(fresh_blend, report=_with_warnings(cornell_report, WARNINGS[:2])))
    labels = list(box.walk(Label))
    assert [label.text for label in labels if label.icon == "ERROR"] == WARNINGS[:2]
    assert "more warning" not in labels[-1].text


def test_partial_and_lightmap_reports(fresh_blend, cornell_report):
    rep = json.loads(cornell_report)
    partial = dict(rep, elements=0, unshot_fraction=0.25,
                   warnings=["Cancelled at 40% with 25.0% of the power unshot: the partial "
                             "result was kept"])
    lines = [label.text for label in _report_box(draw_all(fresh_blend, report=json.dumps(partial))).walk(Label)]
    assert lines[0] == "Last bake: cancelled, partial result kept (unshot 25.0%)" and len(lines) == 2
    lm = dict(rep, lightmaps=["Floor_LM", "Walls_LM"], lightmap_texels=12345,
              seconds=dict(rep["seconds"], lightmap=1.5))
    lines = [label.text for label in _report_box(draw_all(fresh_blend, report=json.dumps(lm))).walk(Label)]
    assert "2 lightmap(s), 12345 texels, 1.50 s" in lines


def test_a_report_that_is_not_json_draws_nothing(fresh_blend):
    assert _report_box(draw_all(fresh_blend, report="{not json")) is None


def test_every_column_heading_is_drawn(fresh_blend):
    for state in STATES.values():
        for idname, root in draw_all(fresh_blend, state).items():
            unused = [layout.heading for layout in root.unused_headings()]
            assert not unused, f"{idname}: headings Blender would not draw: {unused}"
