"""Operators: Bake (modal in the UI, synchronous in scripts and background mode), Clear and the
quality presets. Thin: read settings, drive the :class:`~.api.BakeJob`, report."""
import time

import bpy

from ..addon.properties import apply_preset, core_settings, setting_props
from ..core.errors import RadiosityError
from ..core.settings import PRESETS
from . import api

#: Events the modal bake lets through to Blender: looking around the viewport while the light
#: converges. Everything else (edits that could delete what is being baked) waits for the bake.
_NAVIGATION = {"MIDDLEMOUSE", "WHEELUPMOUSE", "WHEELDOWNMOUSE", "WHEELINMOUSE", "WHEELOUTMOUSE",
               "MOUSEMOVE", "INBETWEEN_MOUSEMOVE", "TRACKPADPAN", "TRACKPADZOOM", "MOUSEROTATE",
               "MOUSESMARTZOOM", "NDOF_MOTION", "NUMPAD_0", "NUMPAD_1", "NUMPAD_2", "NUMPAD_3",
               "NUMPAD_4", "NUMPAD_5", "NUMPAD_6", "NUMPAD_7", "NUMPAD_8", "NUMPAD_9",
               "NUMPAD_PERIOD", "NUMPAD_PLUS", "NUMPAD_MINUS", "NUMPAD_SLASH", "TIMER_REPORT"}
#: Whether a modal bake runs (one at a time: a second one would snapshot the first's preview).
_running = False
#: Seconds of work per timer tick (the UI stays responsive between ticks) and between previews.
_TICK_WORK = 0.1
_PREVIEW_EVERY = 0.5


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


def _new_job(context, values, progress=None, relight="AUTO"):
    return api.BakeJob(
        context.scene, progress=progress, settings=core_settings(values), relight=relight,
        selected_only=values["selected_only"],
        output=values["output"], attribute_name=values["attribute_name"],
        material_hookup=values["material_hookup"], lightmap_uv=values["lightmap_uv"],
        lightmap_shared=values["lightmap_shared"], lightmap_save=values["lightmap_save"])


def _view3d_spaces(context):
    screen = context.screen
    if screen is None:
        return []
    return [(area, area.spaces.active) for area in screen.areas if area.type == "VIEW_3D"]


class _BakeOperator:
    """What Bake and Relight share (a plain mixin: Blender must not see one registered operator
    class subclass another, it loses the first one's Python class)."""

    #: Reuse the last bake's geometry work when only colours and strengths changed.
    _relight = "AUTO"

    @classmethod
    def poll(cls, context):
        if context.scene is None:
            return False
        if context.mode != "OBJECT":
            cls.poll_message_set("Switch to Object Mode to bake")
            return False
        if _running:
            cls.poll_message_set("A radiosity bake is running (Esc in its window cancels it)")
            return False
        return True

    # -- synchronous: scripts, background mode ------------------------------------------------
    def execute(self, context):
        values = _settings_from(self, context)
        wm = context.window_manager
        background = bpy.app.background
        try:
            # Headless runs show their progress in the log, a line at a time.
            job = _new_job(context, values, progress=(
                api.progress_lines("Radiosity {fraction:4.0%}: {message}") if background else None),
                relight=self._relight)
            wm.progress_begin(0, 100)
            try:
                while job.step(0.5 if background else 0.0):
                    wm.progress_update(int(100 * job.fraction))
                report = job.finish()
            finally:
                wm.progress_end()
        except RadiosityError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        if background:
            print(f"Radiosity done: {report.summary()}", flush=True)
        self._finished(context, report, values)
        return {"FINISHED"}

    # -- modal: the UI -------------------------------------------------------------------------
    def invoke(self, context, event):
        global _running
        if bpy.app.background or context.window is None:
            return self.execute(context)
        self._values = _settings_from(self, context)
        try:
            self._job = _new_job(context, self._values, relight=self._relight)
        except RadiosityError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        props = context.scene.radiosity
        self._live = bool(props.live_preview)
        self._keep = bool(props.keep_partial)
        self._shading = {}          # space → colour type before the preview changed it
        self._last_preview = time.perf_counter()
        wm = context.window_manager
        wm.progress_begin(0, 100)
        self._timer = wm.event_timer_add(0.02, window=context.window)
        wm.modal_handler_add(self)
        _running = True
        self._status(context, "starting")
        return {"RUNNING_MODAL"}

    def _status(self, context, message):
        if context.workspace is not None:
            context.workspace.status_text_set(
                f"Radiosity {self._job.fraction:.0%}: {message}    Esc: cancel"
                + (" (keeps the partial result)" if self._keep and self._job.attributes else ""))

    def _end(self, context):
        global _running
        _running = False
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
            wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)

    def _restore_shading(self):
        for space, color_type in self._shading.items():
            try:
                space.shading.color_type = color_type
            except ReferenceError:      # the view was closed meanwhile
                pass
        self._shading = {}

    def _show_preview(self, context):
        if not self._job.preview():
            return
        for area, space in _view3d_spaces(context):
            if space.shading.type == "SOLID" and space.shading.color_type != "VERTEX":
                self._shading.setdefault(space, space.shading.color_type)
                space.shading.color_type = "VERTEX"
            area.tag_redraw()

    def _fail(self, context, exc):
        """Any error mid-bake: drop the job (its preview is put back), end, report."""
        try:
            self._job.cancel()
        except Exception:       # the scene's data may be gone; nothing more to put back
            pass
        self._end(context)
        self._restore_shading()
        self._redraw(context)
        text = str(exc) if isinstance(exc, RadiosityError) else f"{type(exc).__name__}: {exc}"
        self.report({"ERROR"}, text)
        return {"CANCELLED"}

    def modal(self, context, event):
        job = self._job
        try:
            if event.type == "ESC" and event.value == "PRESS":
                report = job.cancel(keep_partial=self._keep)
                self._end(context)
                self._redraw(context)
                if report is None:
                    self._restore_shading()
                    self.report({"WARNING"}, "Radiosity bake cancelled; nothing was changed")
                    return {"CANCELLED"}
                self._shading = {}             # the views show the kept attribute
                self.report({"WARNING"}, report.warnings[-1])
                return {"FINISHED"}       # the kept partial result is one undo step
            if event.type == "TIMER":
                # Any TIMER event of this window drives the bake: ours, every 0.02 s.
                more = job.step(_TICK_WORK)
                context.window_manager.progress_update(int(100 * job.fraction))
                self._status(context, job.message)
                now = time.perf_counter()
                if more and self._live and now - self._last_preview >= _PREVIEW_EVERY:
                    self._show_preview(context)
                    self._last_preview = time.perf_counter()
                if more:
                    return {"RUNNING_MODAL"}
                report = job.finish()
                self._end(context)
                if self._values["output"] == "LIGHTMAP":
                    self._restore_shading()     # the preview attribute is gone
                self._shading = {}
                self._finished(context, report, self._values)
                return {"FINISHED"}    # one undo step: the whole bake
        except Exception as exc:       # never leave a half-ended modal bake behind
            return self._fail(context, exc)
        if event.type in _NAVIGATION or event.type.startswith(("TIMER", "NDOF_")):
            return {"PASS_THROUGH"}    # looking around; other handlers' timers (smooth view)
        return {"RUNNING_MODAL"}

    def cancel(self, context):
        # Blender stops the modal bake itself (a file is loaded, the window closes): drop the
        # job, putting back what the preview wrote where that data still exists.
        try:
            self._job.cancel()
        except ReferenceError:      # the scene's data is already gone
            pass
        self._end(context)
        self._restore_shading()

    def _redraw(self, context):
        for area, _ in _view3d_spaces(context):
            area.tag_redraw()

    def _finished(self, context, report, values):
        for w in report.warnings:
            self.report({"WARNING"}, w)
        self.report({"INFO"}, f"Radiosity: {len(report.objects)} object(s), {report.summary()}")
        for area, space in _view3d_spaces(context):
            if space.shading.type == "SOLID" and values["output"] != "LIGHTMAP":
                space.shading.color_type = "VERTEX"
            area.tag_redraw()


class RADIOSITY_OT_bake(_BakeOperator, bpy.types.Operator):
    """Bake diffuse global illumination into color attributes or lightmaps with the radiosity method (Esc cancels)"""

    bl_idname = "radiosity.bake"
    bl_label = "Bake Radiosity"
    bl_options = {"REGISTER", "UNDO"}
    __annotations__ = _operator_props()
    _relight = "AUTO"


class RADIOSITY_OT_relight(_BakeOperator, bpy.types.Operator):
    """Re-solve the last bake with the current material colours, emission and light strengths, reusing its geometry, visibility and form factors (well under a second for a room)"""

    bl_idname = "radiosity.relight"
    bl_label = "Relight Radiosity"
    bl_options = {"REGISTER", "UNDO"}
    __annotations__ = _operator_props()
    _relight = "ONLY"

    @classmethod
    def poll(cls, context):
        if not super().poll(context):
            return False
        if api.relight_cache(context.scene) is None:
            cls.poll_message_set("Bake first: a relight re-solves the last bake of this session")
            return False
        return True


class RADIOSITY_OT_clear(bpy.types.Operator):
    """Remove everything the radiosity bake added (attributes, lightmaps and their UV maps, display nodes and materials, refined copies)"""

    bl_idname = "radiosity.clear"
    bl_label = "Clear Radiosity"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        n = api.clear(context.scene)
        self.report({"INFO"}, f"Radiosity: cleared {n} datablock(s)")
        return {"FINISHED"}


class RADIOSITY_OT_preset(bpy.types.Operator):
    """Set the quality settings to a preset (element size and output are kept)"""

    bl_idname = "radiosity.preset"
    bl_label = "Radiosity Quality Preset"
    bl_options = {"REGISTER", "UNDO"}

    __annotations__ = {"preset": bpy.props.EnumProperty(
        name="Preset", items=[(k, label, desc) for k, (label, desc, _) in PRESETS.items()])}

    @classmethod
    def description(cls, context, properties):
        label, desc, _ = PRESETS[properties.preset]
        return f"{label}: {desc}"

    def execute(self, context):
        apply_preset(context.scene.radiosity, self.preset)
        self.report({"INFO"}, f"Radiosity: {PRESETS[self.preset][0]} quality")
        return {"FINISHED"}


classes = (RADIOSITY_OT_bake, RADIOSITY_OT_relight, RADIOSITY_OT_clear, RADIOSITY_OT_preset)


@bpy.app.handlers.persistent
def _forget_caches(*_):
    """A file is loaded: the relight caches belong to the scenes that were open."""
    api.forget_caches()


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.app.handlers.load_pre.append(_forget_caches)


def unregister():
    if _forget_caches in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_forget_caches)
    api.forget_caches()
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
