"""The Python API: ``radiosity_baker.bake(scene, **settings)`` and ``clear(scene)``.

One entry point used by the operator, the CLI, scripts and tests. Everything is validated and
solved before anything is written, so an error leaves the .blend as it was.
"""
import dataclasses
import json
import logging
import time

import bpy

from ..core import BakeSettings, bake_scene
from ..core.errors import InvalidSettingsError
from ..core.lightmap import bake_lightmaps
from . import adapter

log = logging.getLogger(__name__)

#: Options that concern Blender output, not the engine.
OUTPUT_OPTIONS = {"selected_only": False, "output": "ATTRIBUTE", "attribute_name": "Radiosity",
                  "material_hookup": False, "lightmap_uv": adapter.LIGHTMAP_UV,
                  "lightmap_shared": False, "lightmap_save": "PACK"}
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
    if settings is not None:
        settings = settings.with_(**engine) if engine else settings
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
        ``selected_only``, ``output`` ('ATTRIBUTE', 'REFINED_COPY', 'LIGHTMAP' or 'BOTH' —
        attributes and lightmaps), ``attribute_name``, ``material_hookup`` (show the result in
        the viewport and renders), ``lightmap_uv`` (the lightmap UV map: made with xatlas, or
        the user's own if one of that name exists), ``lightmap_shared`` (one atlas image for
        all objects), ``lightmap_save`` ('PACK' into the .blend, or OpenEXR files beside it: 'EXR' 32-bit,
        'EXR_HALF' half float).

    Raises
    ------
    RadiosityError — with a message for the user; nothing is written then.
    """
    settings, out = split_options(kwargs)
    ctx = _Context(scene)
    export = adapter.export_scene(ctx, selected_only=out["selected_only"])
    refined = out["output"] == "REFINED_COPY"
    lightmaps = out["output"] in ("LIGHTMAP", "BOTH")
    attributes = out["output"] in ("ATTRIBUTE", "BOTH")
    if refined and not settings.element_output:
        settings = settings.with_(element_output=True)   # the copies show every element
    if attributes or refined:
        adapter.check_writable(export, out["attribute_name"], refined)
    groups = (adapter.plan_lightmaps(export, settings, out["lightmap_uv"], out["lightmap_shared"])
              if lightmaps else [])
    solve_share = 0.8 if lightmaps else 1.0
    result = bake_scene(export.scene, settings, should_cancel=should_cancel,
                        progress=(None if progress is None
                                  else lambda f, m: progress(solve_share * f, m)))
    notes = []
    maps = []
    if lightmaps:
        t = time.perf_counter()
        targets, more = adapter.lightmap_targets(export, result, groups, settings,
                                                 out["lightmap_uv"])
        notes += more
        maps = bake_lightmaps(result, targets, settings, should_cancel=should_cancel,
                              progress=(None if progress is None else
                                        lambda f, m: progress(0.8 + 0.2 * f, m)))
        result = dataclasses.replace(result, report=dataclasses.replace(
            result.report, seconds=dict(result.report.seconds, lightmap=time.perf_counter() - t),
            lightmap_texels=int(sum(m.mask.sum() for m in maps))))

    # Everything below writes; nothing above did.
    written = []
    images = []
    if refined:
        written = adapter.write_refined_copies(export, result, out["attribute_name"], ctx)
        hooked_objects = [ctx.scene.objects[n] for n in written if n in ctx.scene.objects]
    elif attributes:
        written, more = adapter.write_attributes(export, result, out["attribute_name"])
        notes += more
        hooked_objects = [obj for _, obj in export.targets if obj.name in written]
    if lightmaps:
        images, more = adapter.write_lightmaps(export, result, groups, targets, maps,
                                               out["lightmap_uv"], out["lightmap_save"],
                                               ctx.scene)
        notes += more
        written = sorted(set(written) | {o.name for g in groups for _, o in g.objects})
    if out["material_hookup"]:
        if lightmaps:
            adapter.hook_lightmap_materials(groups, images, out["lightmap_uv"],
                                            multiply=settings.lightmap_content == "IRRADIANCE")
        else:
            adapter.hook_materials(hooked_objects, out["attribute_name"])
    report = dataclasses.replace(result.report, objects=tuple(written),
                                 warnings=tuple(result.report.warnings) + tuple(notes),
                                 lightmaps=tuple(i.name for i in images))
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
