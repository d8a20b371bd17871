"""Operators: Bake and Clear. Thin: read settings, call the API, report."""
import bpy

from ..addon.properties import core_settings, setting_props
from ..core.errors import RadiosityError
from . import api


def _settings_from(operator, context):
    """Scene settings, overridden by any operator property set by the caller."""
    props = context.scene.radiosity
    values = {}
    for name in setting_props():
        if operator.properties.is_property_set(name):
            values[name] = getattr(operator, name)
        else:
            values[name] = getattr(props, name)
    return values


def _operator_props():
    props = setting_props()
    for p in props.values():
        # Overrides only: never remembered between calls.
        p.keywords["options"] = {"SKIP_SAVE"}
    return props


class RADIOSITY_OT_bake(bpy.types.Operator):
    """Bake diffuse global illumination into color attributes or lightmaps with the radiosity method"""

    bl_idname = "radiosity.bake"
    bl_label = "Bake Radiosity"
    bl_options = {"REGISTER", "UNDO"}
    __annotations__ = _operator_props()

    @classmethod
    def poll(cls, context):
        if context.scene is None:
            return False
        if context.mode != "OBJECT":
            cls.poll_message_set("Switch to Object Mode to bake")
            return False
        return True

    def execute(self, context):
        values = _settings_from(self, context)
        try:
            settings = core_settings(values)
            wm = context.window_manager
            workspace = context.workspace

            def progress(fraction, message):
                wm.progress_update(int(100 * fraction))
                if workspace is not None:   # the status bar: "Radiosity 42 %: shot …, about 8 s left"
                    workspace.status_text_set(f"Radiosity {fraction:.0%}: {message}")

            wm.progress_begin(0, 100)
            try:
                report = api.bake(
                    context.scene, settings=settings, selected_only=values["selected_only"],
                    output=values["output"], attribute_name=values["attribute_name"],
                    material_hookup=values["material_hookup"], lightmap_uv=values["lightmap_uv"],
                    lightmap_shared=values["lightmap_shared"], lightmap_save=values["lightmap_save"],
                    progress=progress)
            finally:
                wm.progress_end()
                if workspace is not None:
                    workspace.status_text_set(None)
        except RadiosityError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        for w in report.warnings:
            self.report({"WARNING"}, w)
        self.report({"INFO"}, f"Radiosity: {len(report.objects)} object(s), {report.summary()}")
        if context.screen is not None:
            for area in context.screen.areas:
                if area.type == "VIEW_3D":
                    shading = area.spaces.active.shading
                    if shading.type == "SOLID" and values["output"] != "LIGHTMAP":
                        shading.color_type = "VERTEX"
                    area.tag_redraw()
        return {"FINISHED"}


class RADIOSITY_OT_clear(bpy.types.Operator):
    """Remove everything the radiosity bake added (attributes, lightmaps and their UV maps, display nodes and materials, refined copies)"""

    bl_idname = "radiosity.clear"
    bl_label = "Clear Radiosity"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        n = api.clear(context.scene)
        self.report({"INFO"}, f"Radiosity: cleared {n} datablock(s)")
        return {"FINISHED"}


classes = (RADIOSITY_OT_bake, RADIOSITY_OT_clear)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
