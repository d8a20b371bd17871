"""Radiosity Baker: bakes diffuse global illumination of interiors with the radiosity method.

Importing this package (or ``radiosity_baker.core``) never imports bpy; Blender modules load in
:func:`register` and in the API functions below.
"""


def register():
    """Register the add-on's properties, operators and panels (Blender calls this)."""
    from . import addon
    addon.register()


def unregister():
    """Unregister everything :func:`register` added, in reverse order."""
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


def clear(scene=None):
    """Remove everything a bake added to ``scene``; returns the number of objects cleaned."""
    from .operators import api
    return api.clear(scene)
