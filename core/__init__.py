"""The radiosity engine: numpy + embreex, never bpy.

Data flows one way: :class:`~.scene.Scene` → :func:`~.hierarchy.build_hierarchy` →
form factors (:mod:`.formfactor`, :mod:`.visibility`) → :func:`~.solver.solve` →
:class:`~.solver.Solution`, which the adapter writes back. :func:`bake_scene` runs it all.
"""
from .errors import (BakeCancelled, InvalidGeometryError, InvalidSettingsError,
                     MissingDependencyError, NoLightError, RadiosityError)
from .pipeline import BakeReport, BakeResult, bake_scene
from .scene import Geometry, Lights, Materials, Scene
from .settings import BakeSettings

__all__ = [
    "BakeCancelled", "BakeReport", "BakeResult", "BakeSettings", "Geometry", "InvalidGeometryError",
    "InvalidSettingsError", "Lights", "Materials", "MissingDependencyError", "NoLightError",
    "RadiosityError", "Scene", "bake_scene",
]
