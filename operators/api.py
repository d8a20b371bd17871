"""The Python API: ``radiosity_baker.bake(scene, **settings)`` and ``clear(scene)``.

One entry point used by the operator, the CLI, scripts and tests. Everything is validated and
solved before anything is written, so an error leaves the .blend as it was.
"""
import dataclasses
import json
import logging
import time

import bpy

from ..core import BakeReport, BakeSettings, bake_steps
from ..core.errors import BakeCancelled, InvalidSettingsError, RadiosityError
from ..core.lightmap import bake_lightmaps_steps
from ..core.pipeline import lit_between_corners_warning
from ..core.settings import preset_settings
from ..core.steps import scaled
from . import adapter

log = logging.getLogger(__name__)

#: Options that concern Blender output, not the engine.
OUTPUT_OPTIONS = {"selected_only": False, "output": "ATTRIBUTE", "attribute_name": "Radiosity",
                  "material_hookup": False, "lightmap_uv": adapter.LIGHTMAP_UV,
                  "lightmap_shared": False, "lightmap_save": "PACK", "relight": "AUTO"}
#: ``relight=``: reuse the last bake's geometry work when it matches (AUTO), require it (ONLY:
#: the Relight operator), or neither use nor keep it (OFF).
RELIGHT = ("AUTO", "ONLY", "OFF")
#: Per Blender scene (by name): the core BakeCache of its last bake — hierarchy, Embree scene,
#: direct-light visibility and form factors — for relighting. Lives for the session; dropped
#: by Clear, by loading a file and by :func:`forget_caches`.
_CACHES = {}


def forget_caches(scene=None):
    """Drop the relight cache of ``scene`` (or of every scene) and free its memory."""
    names = list(_CACHES) if scene is None else [scene.name_full]
    for name in names:
        cache = _CACHES.pop(name, None)
        if cache is not None:
            cache.close()


def relight_cache(scene):
    """The relight cache of the Blender ``scene``, or None."""
    return _CACHES.get(scene.name_full)
#: What a bake writes: colour attributes, refined copies, lightmaps, or attributes and lightmaps.
OUTPUTS = ("ATTRIBUTE", "REFINED_COPY", "LIGHTMAP", "BOTH")
LIGHTMAP_SAVE = ("PACK", "EXR", "EXR_HALF")


def split_options(kwargs):
    """(BakeSettings, output options) from keyword arguments; unknown names are refused."""
    out = dict(OUTPUT_OPTIONS)
    engine = {}
    for key, value in kwargs.items():
        if key in OUTPUT_OPTIONS:
            out[key] = value
        else:
            engine[key] = value
    settings = engine.pop("settings", None)
    preset = engine.pop("preset", None)
    if settings is not None and preset is not None:
        raise InvalidSettingsError("Give either settings= or preset=, not both")
    if settings is not None:
        settings = settings.with_(**engine) if engine else settings
    elif preset is not None:
        settings = preset_settings(preset, **engine)   # the preset, then the keywords on top
    else:
        settings = BakeSettings.from_kwargs(**engine)
    if out["output"] not in OUTPUTS:
        raise InvalidSettingsError(f"output = {out['output']!r}: must be one of {', '.join(OUTPUTS)}")
    if not str(out["attribute_name"]).strip():
        raise InvalidSettingsError("attribute_name must not be empty")
    if not str(out["lightmap_uv"]).strip():
        raise InvalidSettingsError("lightmap_uv must not be empty")
    if out["lightmap_save"] not in LIGHTMAP_SAVE:
        raise InvalidSettingsError(f"lightmap_save = {out['lightmap_save']!r}: must be PACK, EXR or EXR_HALF")
    if out["relight"] not in RELIGHT:
        raise InvalidSettingsError(f"relight = {out['relight']!r}: must be AUTO, ONLY or OFF")
    return settings, out


class _Context:
    """The scene, view layer and depsgraph a bake reads (any scene, not only the context's)."""

    def __init__(self, scene):
        ctx = bpy.context
        self.scene = scene or ctx.scene
        if ctx.scene is self.scene and ctx.view_layer is not None:
            self.view_layer = ctx.view_layer
        else:
            self.view_layer = self.scene.view_layers[0]
        self._depsgraph = self.view_layer.depsgraph

    def evaluated_depsgraph_get(self):
        self._depsgraph.update()
        return self._depsgraph


#: The colour attribute a live preview writes when the output is not a colour attribute
#: (removed when the bake finishes or is cancelled).
PREVIEW_ATTRIBUTE = "Radiosity Preview"


def _job_steps(export, groups, settings, out, cache, scene, lightmaps):
    """A job's work in steps: the core bake, then its lightmaps; returns (result, lightmap
    targets, lightmaps, notes)."""
    share = 0.8 if lightmaps else 1.0
    keep = out["relight"] != "OFF"
    result = yield from scaled(bake_steps(export.scene, settings, cache=cache, keep_cache=keep),
                               0.0, share)
    if result.cache is not None and result.cache is not cache:
        forget_caches(scene)       # the geometry changed: the new work replaces it
        _CACHES[scene.name_full] = result.cache
    notes, maps, targets = [], [], []
    if lightmaps:
        t = time.perf_counter()
        export.drop_removed(groups)
        targets, more = yield from scaled(adapter.lightmap_targets(
            export, result, groups, settings, out["lightmap_uv"]), share, share)
        notes += more
        maps = yield from scaled(bake_lightmaps_steps(result, targets, settings), share, 1.0)
        result = dataclasses.replace(result, report=dataclasses.replace(
            result.report, seconds=dict(result.report.seconds,
                                        lightmap=time.perf_counter() - t),
            lightmap_texels=int(sum(m.mask.sum() for m in maps))))
    return result, targets, maps, notes


class BakeJob:
    """One bake of a Blender scene in steps: the stepper the modal operator drives from a timer,
    and tests and headless runs drive directly.

    ``BakeJob(scene, **options)`` reads and checks the scene (raising :class:`RadiosityError`
    before anything is written); each :meth:`step` does a bounded piece of the work; the bake is
    written by :meth:`finish`, or abandoned by :meth:`cancel`. Between steps :meth:`preview`
    writes the partial solution into a colour attribute for the viewport; :meth:`cancel` takes
    it away again, so a cancelled bake leaves the .blend exactly as it was (unless asked to keep
    the partial result).

    Attributes
    ----------
    fraction : float — done, 0..1; message : str — what the last step did
    unshot_fraction : float or None — of the solve, after the last solve step
    state : str — 'RUNNING', 'SOLVED' (ready to write), 'FINISHED', 'CANCELLED' or 'FAILED'
    result : core BakeResult or None — once the solve (and lightmap stage) is done
    report : BakeReport or None — after :meth:`finish`
    """

    def __init__(self, scene=None, progress=None, **kwargs):
        settings, out = split_options(kwargs)
        self.settings, self.options, self.progress = settings, out, progress
        self.ctx = _Context(scene)
        self.export = adapter.export_scene(self.ctx, selected_only=out["selected_only"])
        self.refined = out["output"] == "REFINED_COPY"
        self.lightmaps = out["output"] in ("LIGHTMAP", "BOTH")
        self.attributes = out["output"] in ("ATTRIBUTE", "BOTH")
        if self.refined and not settings.element_output:
            self.settings = settings = settings.with_(element_output=True)  # copies show elements
        if self.attributes or self.refined:
            adapter.check_writable(self.export, out["attribute_name"], self.refined)
        self.groups = (adapter.plan_lightmaps(self.export, settings, out["lightmap_uv"],
                                              out["lightmap_shared"]) if self.lightmaps else [])
        self.preview_attribute = out["attribute_name"] if self.attributes else PREVIEW_ATTRIBUTE
        if self.refined and out["relight"] == "ONLY":
            raise RadiosityError("Relight works for colour-attribute and lightmap outputs: a "
                                 "refined copy is refined by the light itself, so bake it again")
        self.cache = None if out["relight"] == "OFF" else _CACHES.get(self.ctx.scene.name_full)
        if self.cache is not None and not self.cache.matches(self.export.scene, settings):
            if out["relight"] == "ONLY":
                raise RadiosityError(
                    "Nothing to relight: the geometry, a light's placement or size, or a quality "
                    "setting changed since the last bake of this scene (a relight may change only "
                    "colours, emission and light strengths). Bake again")
            self.cache = None
        elif self.cache is None and out["relight"] == "ONLY":
            raise RadiosityError("Nothing to relight: bake this scene first (a relight re-solves "
                                 "the last bake of this session with new colours and strengths)")
        self.fraction, self.message, self.unshot_fraction = 0.0, "starting", None
        self.state = "RUNNING"
        self.report = None
        self.result = None            # the core BakeResult, once solved
        self._partial = None          # callable → core Preview, valid until the next step
        self._snapshot = None         # what the preview changed, to put back
        self._output = None
        # The work holds no reference to the job, so a job dropped in any state is freed at
        # once, in the thread that dropped it — not by the cycle collector, which may run in a
        # worker thread of the next job and wait there on this one's worker (a deadlock).
        self._steps = _job_steps(self.export, self.groups, settings, out, self.cache,
                                 self.ctx.scene, self.lightmaps)



    def step(self, seconds=0.0):
        """Do at least one piece of work, and more until ``seconds`` have passed; returns True
        while there is more to do (False once the bake is ready for :meth:`finish`)."""
        if self.state != "RUNNING":
            return False
        t_end = time.perf_counter() + seconds
        try:
            while True:
                try:
                    step = next(self._steps)
                except StopIteration as stop:
                    self._output = stop.value
                    self.result = stop.value[0]
                    self.state, self.fraction = "SOLVED", 1.0
                    return False
                self.fraction, self.message = step.fraction, step.message
                if step.unshot_fraction is not None:
                    self.unshot_fraction = step.unshot_fraction
                if step.preview is not None:
                    self._partial = step.preview
                if self.progress is not None:
                    self.progress(step.fraction, step.message)
                    if self.state != "RUNNING":      # the callback cancelled the job
                        return False
                if time.perf_counter() >= t_end:
                    return True
        except BaseException:
            self.state = "FAILED"
            self._partial = None
            self._restore()
            raise

    def partial(self):
        """The latest partial result (a core :class:`Preview`: corner radiance and unshot
        fraction; during the form-factor half of a Gauss-Seidel solve, the emitters and the
        direct light only), or None before the first and after the job ended."""
        return self._partial() if self._partial is not None else None

    # -- live preview -------------------------------------------------------------------------
    def preview(self):
        """Write the latest partial result into the preview colour attribute (the output
        attribute, or 'Radiosity Preview' for other outputs) and make it the active one.
        Returns False when there is nothing to show or the name belongs to the user."""
        if self.state != "RUNNING":
            return False
        partial = self.partial()
        if partial is None:
            return False
        name = self.preview_attribute
        self.export.drop_removed(self.groups)
        if adapter.other_attribute_named(self.export, name):
            return False          # ours, but no longer a colour attribute: not touched
        if self._snapshot is None:
            if not self.attributes:
                try:
                    adapter.check_writable(self.export, name, False)
                except RadiosityError:
                    return False
            self._snapshot = adapter.attribute_snapshot(self.export, name)
        adapter.write_attributes(self.export, partial, name)
        return True

    def _restore(self):
        if self._snapshot is not None:
            adapter.restore_attributes(self._snapshot, self.preview_attribute)
            self._snapshot = None

    # -- the end ------------------------------------------------------------------------------
    def cancel(self, keep_partial=False):
        """Stop the bake. Everything the preview wrote is put back, so the scene is exactly as
        before — or, with ``keep_partial``, the latest partial result is written as the output
        colour attribute (output 'ATTRIBUTE' or 'BOTH' only). Returns a report of the partial
        result written, or None."""
        if self.state in ("FINISHED", "CANCELLED"):
            return None
        keep = keep_partial and self.attributes and self.state == "RUNNING"
        partial = self.partial() if keep else None
        self._steps.close()
        self.export.drop_removed(self.groups)
        self._restore()
        self.state = "CANCELLED"
        self._partial = None
        if partial is None:
            return None
        name = self.options["attribute_name"]
        written, notes = adapter.write_attributes(self.export, partial, name)
        if self.options["material_hookup"]:
            adapter.hook_materials([o for _, o in self.export.targets if o.name in written], name)
        left = ("" if partial.unshot_fraction is None
                else f" with {partial.unshot_fraction:.1%} of the power unshot")
        warning = f"Cancelled at {self.fraction:.0%}{left}: the partial result was kept"
        self.report = BakeReport(seconds={}, patches=0, elements=0, receivers=0, shots=0, rays=0,
                                 unshot_fraction=(1.0 if partial.unshot_fraction is None
                                                  else partial.unshot_fraction), element_size=0.0,
                                 patch_size=0.0, warnings=tuple(notes) + (warning,),
                                 objects=tuple(written))
        self._store_report()
        return self.report

    def finish(self):
        """Run what is left, then write the result; returns the :class:`BakeReport`."""
        if self.state == "FINISHED":
            return self.report
        if self.state not in ("RUNNING", "SOLVED"):
            raise RuntimeError(f"the bake was {self.state.lower()}")
        while self.step(60.0):
            pass
        gone = self.export.drop_removed(self.groups)
        self._restore()
        result, targets, maps, notes = self._output
        notes = [f"Object '{n}' was deleted during the bake: its result was not written"
                 for n in gone] + list(notes)
        self.report = _write(self, result, targets, maps, list(notes))
        self.state, self._partial = "FINISHED", None
        self._store_report()
        return self.report

    def _store_report(self):
        scene = self.ctx.scene
        if hasattr(scene, "radiosity"):
            scene.radiosity.last_report = json.dumps(self.report.as_dict())
        for w in self.report.warnings:
            log.warning(w)


def _write(job, result, targets, maps, notes):
    """Everything a finished bake writes (nothing before this did); returns the report."""
    export, groups, out, ctx = job.export, job.groups, job.options, job.ctx
    written, images = [], []
    hooked_objects = []
    if job.refined:
        written = adapter.write_refined_copies(export, result, out["attribute_name"], ctx)
        hooked_objects = [ctx.scene.objects[n] for n in written if n in ctx.scene.objects]
    elif job.attributes:
        written, more = adapter.write_attributes(export, result, out["attribute_name"])
        notes += more
        if result.lit_between_corners:
            notes.append(lit_between_corners_warning(result.lit_between_corners))
        hooked_objects = [obj for _, obj in export.targets if obj.name in written]
    if job.lightmaps:
        images, more = adapter.write_lightmaps(export, result, groups, targets, maps,
                                               out["lightmap_uv"], out["lightmap_save"],
                                               ctx.scene)
        notes += more
        written = sorted(set(written) | {o.name for g in groups for _, o in g.objects})
    if out["material_hookup"]:
        if job.lightmaps:
            adapter.hook_lightmap_materials(groups, images, out["lightmap_uv"],
                                            multiply=job.settings.lightmap_content == "IRRADIANCE")
        else:
            adapter.hook_materials(hooked_objects, out["attribute_name"])
    return dataclasses.replace(result.report, objects=tuple(written),
                               warnings=tuple(result.report.warnings) + tuple(notes),
                               lightmaps=tuple(i.name for i in images))


def progress_lines(template, every=0.1, seconds=5.0):
    """A ``progress(fraction, message)`` callable that prints ``template.format(fraction=…,
    message=…)`` for headless runs: a line per ``every`` of progress or per ``seconds``,
    whichever comes first, and the last one."""
    shown = [-1.0, 0.0]      # fraction and time of the last line printed

    def progress(fraction, message):
        now = time.perf_counter()
        if fraction - shown[0] >= every or now - shown[1] >= seconds or fraction >= 1.0:
            print(template.format(fraction=fraction, message=message), flush=True)
            shown[:] = [fraction, now]
    return progress


def bake(scene=None, progress=None, should_cancel=None, **kwargs):
    """Bake ``scene`` and write the result; returns the :class:`BakeReport`.

    Parameters
    ----------
    scene : bpy.types.Scene or None — default: the context scene
    progress : callable(fraction, message) or None
    should_cancel : callable() -> bool or None
    **kwargs : BakeSettings fields (or ``settings=BakeSettings(...)``, or ``preset='PREVIEW'``,
        'MEDIUM', 'HIGH' or 'PRODUCTION' with fields on top) and the output options
        ``selected_only``, ``output`` ('ATTRIBUTE', 'REFINED_COPY', 'LIGHTMAP' or 'BOTH' —
        attributes and lightmaps), ``attribute_name``, ``material_hookup`` (show the result in
        the viewport and renders), ``lightmap_uv`` (the lightmap UV map: made with xatlas, or
        the user's own if one of that name exists), ``lightmap_shared`` (one atlas image for
        all objects), ``lightmap_save`` ('PACK' into the .blend, or OpenEXR files beside it: 'EXR' 32-bit,
        'EXR_HALF' half float), ``relight`` ('AUTO': when only colours, emission or light
        strengths changed since this scene's last bake in the session, re-solve with its
        geometry work instead of redoing it; 'ONLY': that or an error; 'OFF': bake from
        scratch and keep nothing).

    Raises
    ------
    RadiosityError — with a message for the user; nothing is written then.
    """
    job = BakeJob(scene, progress=progress, **kwargs)
    while job.step():
        if should_cancel is not None and should_cancel():
            job.cancel()
            raise BakeCancelled("Bake cancelled; nothing was written")
    return job.finish()


def clear(scene=None):
    """Remove everything bakes added to ``scene``; returns the number of datablocks cleaned."""
    scene = scene or bpy.context.scene
    forget_caches(scene)
    n = adapter.clear(scene)
    if hasattr(scene, "radiosity"):
        scene.radiosity.last_report = ""
    return n
