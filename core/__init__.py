"""The radiosity engine: numpy + embreex, never bpy.

Data flows one way: :class:`~.scene.Scene` → :func:`~.hierarchy.build_hierarchy` →
form factors (:mod:`.formfactor`, :mod:`.visibility`) → :func:`~.solver.solve` →
:class:`~.solver.Solution`, which the adapter writes back. :func:`bake_scene` runs it all;
:func:`bake_steps` runs it in steps (:mod:`.steps`) for a caller that must stay responsive.
"""
from .errors import (BakeCancelled, InvalidGeometryError, InvalidSettingsError,
                     MissingDependencyError, NoLightError, RadiosityError)
from .pipeline import BakeReport, BakeResult, Preview, bake_scene, bake_steps
from .scene import Geometry, Lights, Materials, Scene
from .settings import BakeSettings
from .steps import Step, drive

__all__ = [
    "BakeCancelled", "BakeReport", "BakeResult", "BakeSettings", "Geometry", "InvalidGeometryError",
    "InvalidSettingsError", "Lights", "Materials", "MissingDependencyError", "NoLightError",
    "Preview", "RadiosityError", "Scene", "Step", "bake_scene", "bake_steps", "drive",
]
