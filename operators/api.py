"""The Python API: ``radiosity_baker.bake(scene, **settings)`` and ``clear(scene)``.

One entry point used by the operator, the CLI, scripts and tests. Everything is validated and
solved before anything is written, so an error leaves the .blend as it was.
"""
import dataclasses
import json
import logging

import bpy

from ..core import BakeSettings, bake_scene
from ..core.errors import InvalidSettingsError
from . import adapter

log = logging.getLogger(__name__)

#: Options that concern Blender output, not the engine.
OUTPUT_OPTIONS = {"selected_only": False, "output": "ATTRIBUTE", "attribute_name": "Radiosity",
                  "material_hookup": False}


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
    if settings is not None:
        settings = settings.with_(**engine) if engine else settings
    else:
        settings = BakeSettings.from_kwargs(**engine)
    if out["output"] not in ("ATTRIBUTE", "REFINED_COPY"):
        raise InvalidSettingsError(f"output = {out['output']!r}: must be ATTRIBUTE or REFINED_COPY")
    if not str(out["attribute_name"]).strip():
        raise InvalidSettingsError("attribute_name must not be empty")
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


def bake(scene=None, progress=None, should_cancel=None, **kwargs):
    """Bake ``scene`` and write the result; returns the :class:`BakeReport`.

    Parameters
    ----------
    scene : bpy.types.Scene or None — default: the context scene
    progress : callable(fraction, message) or None
    should_cancel : callable() -> bool or None
    **kwargs : BakeSettings fields (or ``settings=BakeSettings(...)``) and the output options
        ``selected_only``, ``output`` ('ATTRIBUTE' or 'REFINED_COPY'), ``attribute_name``,
        ``material_hookup``.

    Raises
    ------
    RadiosityError — with a message for the user; nothing is written then.
    """
    settings, out = split_options(kwargs)
    ctx = _Context(scene)
    export = adapter.export_scene(ctx, selected_only=out["selected_only"])
    refined = out["output"] == "REFINED_COPY"
    if refined and not settings.element_output:
        settings = settings.with_(element_output=True)   # the copies show every element
    adapter.check_writable(export, out["attribute_name"], refined)
    result = bake_scene(export.scene, settings, progress=progress, should_cancel=should_cancel)

    # Everything below writes; nothing above did.
    notes = []
    if refined:
        written = adapter.write_refined_copies(export, result, out["attribute_name"], ctx)
        hooked_objects = [ctx.scene.objects[n] for n in written if n in ctx.scene.objects]
    else:
        written, notes = adapter.write_attributes(export, result, out["attribute_name"])
        hooked_objects = [obj for _, obj in export.targets if obj.name in written]
    if out["material_hookup"]:
        adapter.hook_materials(hooked_objects, out["attribute_name"])
    report = dataclasses.replace(result.report, objects=tuple(written),
                                 warnings=tuple(result.report.warnings) + tuple(notes))
    if hasattr(ctx.scene, "radiosity"):
        ctx.scene.radiosity.last_report = json.dumps(report.as_dict())
    for w in report.warnings:
        log.warning(w)
    return report


def clear(scene=None):
    """Remove everything bakes added to ``scene``; returns the number of datablocks cleaned."""
    scene = scene or bpy.context.scene
    n = adapter.clear(scene)
    if hasattr(scene, "radiosity"):
        scene.radiosity.last_report = ""
    return n
