"""The Radiosity panel in Properties › Render and the 3D View sidebar (tab 'Radiosity'): bake and
clear, quality presets, the settings that matter, the last bake's report; the rest in collapsed
sub-panels."""
import json

import bpy

from ..core.settings import PRESETS


def _draw_main(layout, context):
    props = context.scene.radiosity
    col = layout.column(align=True)
    row = col.row(align=True)
    row.scale_y = 1.4
    row.operator("radiosity.bake", icon="LIGHT_SUN")
    row.operator("radiosity.relight", icon="FILE_REFRESH", text="")
    row.operator("radiosity.clear", icon="X", text="")
    row = layout.row(align=True)
    for key, (label, _, _) in PRESETS.items():
        row.operator("radiosity.preset", text=label).preset = key
    layout.use_property_split = True
    layout.use_property_decorate = False
    col = layout.column()
    col.prop(props, "element_size")
    col.prop(props, "unshot_threshold")
    col.prop(props, "output")
    if props.output != "LIGHTMAP":
        col.prop(props, "attribute_name")
    if props.output in ("LIGHTMAP", "BOTH"):
        col.prop(props, "lightmap_density")
    col.prop(props, "material_hookup")
    col.prop(props, "selected_only")
    # Users hide a ceiling to look into a room; the bake must not open the room because of it.
    layout.label(text="Bakes what renders (camera icon), hidden in the viewport or not",
                 icon="RESTRICT_RENDER_OFF")
    col = layout.column(heading="While Baking")
    col.prop(props, "live_preview")
    col.prop(props, "keep_partial")
    _draw_report(layout, props)


def _draw_report(layout, props):
    if not props.last_report:
        return
    try:
        rep = json.loads(props.last_report)
    except ValueError:
        return
    box = layout.box()
    col = box.column(align=True)
    if rep.get("elements"):
        col.label(text=f"Last bake: {rep['total_seconds']:.2f} s, {rep['elements']} "
                       "elements", icon="INFO")
        solver = rep.get("solver", "PROGRESSIVE")
        steps = (f"{rep['shots']} shots" if solver == "PROGRESSIVE"
                 else f"{rep.get('iterations', 0)} {solver.replace('_', '-').title()} sweeps")
        col.label(text=f"{steps}, {rep['rays'] / 1e6:.1f} M rays, "
                       f"unshot {rep['unshot_fraction']:.2%}")
        col.label(text=f"Error estimate ≤ {rep.get('error_estimate', 0.0):.2%}")
    else:
        left = rep["unshot_fraction"]
        col.label(text="Last bake: cancelled, partial result kept" + (
            f" (unshot {left:.1%})" if left < 1.0 else ""), icon="INFO")
    if rep.get("lightmaps"):
        col.label(text=f"{len(rep['lightmaps'])} lightmap(s), {rep.get('lightmap_texels', 0)} "
                       f"texels, {rep['seconds'].get('lightmap', 0.0):.2f} s", icon="IMAGE_DATA")
    warnings = rep.get("warnings", [])
    for w in warnings[:4]:
        col.label(text=w, icon="ERROR")
    if len(warnings) > 4:
        col.label(text=f"… {len(warnings) - 4} more warning(s) in the Info editor")


def _draw_quality(layout, context):
    props = context.scene.radiosity
    layout.use_property_split = True
    layout.use_property_decorate = False
    col = layout.column()
    for name in ("patch_size", "visibility_samples", "light_samples", "world_samples",
                 "auto_portals", "form_factor_method"):
        col.prop(props, name)
    if props.form_factor_method == "HEMICUBE":
        col.prop(props, "hemicube_resolution")
    layout.separator()
    col = layout.column()
    for name in ("max_depth", "subdivision_threshold", "subdivision_floor", "element_budget"):
        col.prop(props, name)


def _draw_lightmap(layout, context):
    props = context.scene.radiosity
    layout.use_property_split = True
    layout.use_property_decorate = False
    layout.active = props.output in ("LIGHTMAP", "BOTH")
    col = layout.column()
    if props.output not in ("LIGHTMAP", "BOTH"):   # else it is in the main panel
        col.prop(props, "lightmap_density")
    for name in ("lightmap_content", "lightmap_uv", "lightmap_shared", "lightmap_save", "lightmap_supersampling", "lightmap_samples",
                 "lightmap_padding", "lightmap_max_size"):
        col.prop(props, name)


def _draw_solver(layout, context):
    props = context.scene.radiosity
    layout.use_property_split = True
    layout.use_property_decorate = False
    col = layout.column()
    col.prop(props, "solver")
    col.prop(props, "overshoot")
    if props.solver in ("AUTO", "GAUSS_SEIDEL", "JACOBI"):
        col.prop(props, "matrix_budget_mb")
    col.prop(props, "side_output")
    col.prop(props, "skip_degenerate")
    layout.separator()
    col = layout.column()
    col.prop(props, "max_shots")
    col.prop(props, "max_seconds")


#: (id suffix, label, draw function, parent's id suffix or None)
_PANELS = (("", "Radiosity Baker", _draw_main, None),
           ("_quality", "Quality", _draw_quality, ""),
           ("_lightmap", "Lightmap", _draw_lightmap, ""),
           ("_solver", "Solver", _draw_solver, ""))

#: Where the panels show: (id prefix, space, region, extra class attributes)
_PLACES = (("RADIOSITY_PT_render", "PROPERTIES", "WINDOW", {"bl_context": "render"}),
           ("RADIOSITY_PT_sidebar", "VIEW_3D", "UI", {"bl_category": "Radiosity"}))


def _panel_class(prefix, space, region, extra, suffix, label, draw, parent):
    def draw_panel(self, context):
        draw(self.layout, context)

    attrs = dict(extra, bl_idname=prefix + suffix, bl_label=label, bl_space_type=space,
                 bl_region_type=region, __doc__="Bake diffuse global illumination with the "
                 "radiosity method", draw=draw_panel)
    if parent is not None:
        attrs.update(bl_parent_id=prefix + parent, bl_options={"DEFAULT_CLOSED"})
    return type(prefix + suffix, (bpy.types.Panel,), attrs)


classes = tuple(_panel_class(prefix, space, region, extra, *panel)
                for prefix, space, region, extra in _PLACES for panel in _PANELS)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
