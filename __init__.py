"""Radiosity Baker: bakes diffuse global illumination of interiors with the radiosity method.

Importing this package (or ``radiosity_baker.core``) never imports bpy; Blender modules load in
:func:`register` and in the API functions below.
"""


#: What the add-on imports beyond Blender: numpy ships with Blender; embreex (the ray tracer) and
#: xatlas (lightmap UVs) come as wheels inside the extension zip made for each platform.
DEPENDENCIES = ("numpy", "embreex.rtcore_scene", "embreex.mesh_construction", "xatlas")

#: Where to read what to do (in the project's sources; the zip does not carry the docs).
INSTALL_DOCS = "docs/install.md, section \"The error panel\""

_error_panels = ()  # the error panels standing in for the add-on, while they are registered


def dependency_error():
    """``(module, "ExceptionType: text")`` for the first of :data:`DEPENDENCIES` that fails to
    import, or None when all load."""
    import importlib
    for name in DEPENDENCIES:
        try:
            importlib.import_module(name)
        except Exception as exc:  # ImportError, or OSError from a native library that won't load
            return name.split(".")[0], f"{type(exc).__name__}: {exc}"
    return None


def platform_zip():
    """The extension zip made for this computer, e.g. ``radiosity_baker-0.1.0-linux_x64.zip``."""
    import os
    import platform
    import sys
    import tomllib
    try:
        with open(os.path.join(os.path.dirname(__file__), "blender_manifest.toml"), "rb") as fh:
            manifest = tomllib.load(fh)
    except (OSError, tomllib.TOMLDecodeError):  # a pip install carries no manifest
        manifest = {"id": "radiosity_baker", "version": "<version>"}
    system = {"win32": "windows", "darwin": "macos"}.get(sys.platform, sys.platform)
    machine = platform.machine().lower()
    arch = {"x86_64": "x64", "amd64": "x64", "aarch64": "arm64"}.get(machine, machine)
    return f"{manifest['id']}-{manifest['version']}-{system}_{arch}.zip"


def error_lines(module, message):
    """The error panel's text: which module failed, the exception, what to do."""
    import sys
    import textwrap
    py = f"{sys.version_info.major}.{sys.version_info.minor}"
    return [f"Radiosity Baker could not load {module}:",
            *textwrap.wrap(message, 60),
            "",
            "The bundled libraries did not load. Install the zip made",
            f"for this computer ({platform_zip()}, which",
            f"carries them for Python {py}) with Install from Disk, then",
            "restart Blender.",
            f"See {INSTALL_DOCS}."]


def _make_error_panels(module, message):
    import bpy

    lines = error_lines(module, message)

    def draw(self, context):
        col = self.layout.column(align=True)
        col.label(text=lines[0], icon="ERROR")
        for line in lines[1:]:
            col.label(text=line)
        self.layout.operator("screen.userpref_show", text="Open Extensions Preferences",
                             icon="PREFERENCES").section = "EXTENSIONS"

    common = {"bl_label": "Radiosity Baker", "draw": draw,
              "__doc__": "Radiosity Baker could not load a library it needs"}
    return (
        type("RADIOSITY_PT_dependency_error_render", (bpy.types.Panel,),
             {**common, "bl_space_type": "PROPERTIES", "bl_region_type": "WINDOW",
              "bl_context": "render"}),
        type("RADIOSITY_PT_dependency_error_sidebar", (bpy.types.Panel,),
             {**common, "bl_space_type": "VIEW_3D", "bl_region_type": "UI",
              "bl_category": "Radiosity"}),
    )


def register():
    """Register the add-on's properties, operators and panels (Blender calls this).

    When a bundled library fails to import, registers only an error panel that says which and
    what to do (Properties › Render and the 3D View sidebar, tab *Radiosity*), so the add-on
    still enables and tells the user rather than failing with a traceback.
    """
    global _error_panels
    failure = dependency_error()
    if failure is not None:
        import logging
        import bpy
        logging.getLogger(__name__).error("Radiosity Baker could not load %s (%s); see the "
                                          "Radiosity panel and %s", *failure, INSTALL_DOCS)
        _error_panels = _make_error_panels(*failure)
        for cls in _error_panels:
            bpy.utils.register_class(cls)
        return
    from . import addon
    addon.register()


def unregister():
    """Unregister everything :func:`register` added, in reverse order."""
    global _error_panels
    if _error_panels:
        import bpy
        for cls in reversed(_error_panels):
            bpy.utils.unregister_class(cls)
        _error_panels = ()
        return
    from . import addon
    addon.unregister()


def bake(scene=None, **settings):
    """Bake ``scene`` (default: the context scene) headless; returns the bake report.

    Keyword arguments are :class:`radiosity_baker.core.BakeSettings` fields plus ``selected_only``,
    ``refined_copy`` and ``material_hookup``. Raises :class:`radiosity_baker.core.RadiosityError`
    with a message for the user on bad input, leaving the scene unchanged.
    """
    from .operators import api
    return api.bake(scene, **settings)


def relight(scene=None, **settings):
    """Re-solve the last bake of ``scene`` in this session with the scene's current colours,
    emission and light strengths, reusing its hierarchy, Embree scene, direct-light visibility
    and form factors; returns the report. Raises :class:`radiosity_baker.core.RadiosityError`
    when there is nothing to relight (no bake yet, or the geometry, a light's placement or a
    quality setting changed). :func:`bake` does this by itself whenever it can."""
    from .operators import api
    return api.bake(scene, relight="ONLY", **settings)


def bake_job(scene=None, **settings):
    """A bake in steps — ``job.step()``, ``job.preview()``, ``job.cancel()``, ``job.finish()``
    (see :class:`radiosity_baker.operators.api.BakeJob`) — for scripts that show progress or
    stop early. Takes the same arguments as :func:`bake`."""
    from .operators import api
    return api.BakeJob(scene, **settings)


def clear(scene=None):
    """Remove everything a bake added to ``scene``; returns the number of objects cleaned."""
    from .operators import api
    return api.clear(scene)
