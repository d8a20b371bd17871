"""Blender registration: properties, operators, panels — registered in order, unregistered in
reverse."""


def _modules():
    from . import panels, properties
    from ..operators import bake as bake_ops
    return (properties, bake_ops, panels)


def register():
    for module in _modules():
        module.register()


def unregister():
    for module in reversed(_modules()):
        module.unregister()
