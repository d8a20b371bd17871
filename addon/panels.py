"""The Radiosity panel in Properties › Render and the 3D View sidebar."""
import json

import bpy


def _draw(layout, context):
    props = context.scene.radiosity
    col = layout.column(align=True)
    row = col.row(align=True)
    row.scale_y = 1.4
    row.operator("radiosity.bake", icon="LIGHT_SUN")
    row.operator("radiosity.clear", icon="X", text="")
    layout.use_property_split = True
    layout.use_property_decorate = False
    box = layout.column(heading="Quality")
    box.prop(props, "element_size")
    box.prop(props, "patch_size")
    box.prop(props, "unshot_threshold")
    box.prop(props, "visibility_samples")
    box.prop(props, "light_samples")
    box.prop(props, "form_factor_method")
    if props.form_factor_method == "HEMICUBE":
        box.prop(props, "hemicube_resolution")
    sub = layout.column(heading="Subdivision")
    sub.prop(props, "max_depth")
    sub.prop(props, "subdivision_threshold")
    sub.prop(props, "subdivision_floor")
    sub.prop(props, "element_budget")
    out = layout.column(heading="Output")
    out.prop(props, "output")
    if props.output != "LIGHTMAP":
        out.prop(props, "attribute_name")
    if props.output in ("LIGHTMAP", "BOTH"):
        lm = layout.column(heading="Lightmap")
        for name in ("lightmap_density", "lightmap_content", "lightmap_uv", "lightmap_shared",
                     "lightmap_save", "lightmap_supersampling", "lightmap_samples",
                     "lightmap_padding", "lightmap_max_size"):
            lm.prop(props, name)
    out.prop(props, "side_output")
    out.prop(props, "material_hookup")
    out.prop(props, "selected_only")
    out.prop(props, "skip_degenerate")
    sol = layout.column(heading="Solver")
    sol.prop(props, "solver")
    sol.prop(props, "overshoot")
    if props.solver in ("AUTO", "GAUSS_SEIDEL", "JACOBI"):
        sol.prop(props, "matrix_budget_mb")
    lim = layout.column(heading="Limits")
    lim.prop(props, "max_shots")
    lim.prop(props, "max_seconds")
    if props.last_report:
        try:
            rep = json.loads(props.last_report)
        except ValueError:
            return
        box = layout.box()
        box.label(text=f"Last bake: {rep['total_seconds']:.2f} s, {rep['elements'] // 2} elements",
                  icon="INFO")
        solver = rep.get("solver", "PROGRESSIVE")
        steps = (f"{rep['shots']} shots" if solver == "PROGRESSIVE"
                 else f"{rep.get('iterations', 0)} {solver.replace('_', '-').title()} sweeps")
        box.label(text=f"{steps}, {rep['rays'] / 1e6:.1f} M rays, "
                       f"unshot {rep['unshot_fraction']:.2%}")
        energy = rep.get("energy") or {}
        box.label(text=f"Error estimate ≤ {rep.get('error_estimate', 0.0):.2%}, escaped "
                       f"{rep['escaped_fraction']:.1%}, energy balance "
                       f"{energy.get('balance_error', 0.0):.0e}")
        if rep.get("lightmaps"):
            box.label(text=f"{len(rep['lightmaps'])} lightmap(s), {rep.get('lightmap_texels', 0)} "
                           f"texels, {rep['seconds'].get('lightmap', 0.0):.2f} s", icon="IMAGE_DATA")
        for w in rep.get("warnings", [])[:6]:
            box.label(text=w, icon="ERROR")


class RADIOSITY_PT_render(bpy.types.Panel):
    """Bake diffuse global illumination with the radiosity method."""

    bl_label = "Radiosity Baker"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "render"

    def draw(self, context):
        _draw(self.layout, context)


class RADIOSITY_PT_sidebar(bpy.types.Panel):
    """Bake diffuse global illumination with the radiosity method."""

    bl_label = "Radiosity Baker"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Radiosity"

    def draw(self, context):
        _draw(self.layout, context)


classes = (RADIOSITY_PT_render, RADIOSITY_PT_sidebar)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
