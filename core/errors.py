"""Errors meant for users.

Every error a bake can raise for bad input derives from :class:`RadiosityError`; its message names
the object or material at fault and says what to do. Operators catch only this base class.
"""


class RadiosityError(Exception):
    """Base of every error whose message is meant for the user."""


class NoLightError(RadiosityError):
    """The scene has nothing that emits light."""


class InvalidGeometryError(RadiosityError):
    """A mesh has NaN/inf coordinates, zero-area faces or another defect the bake cannot use."""


class InvalidSettingsError(RadiosityError):
    """A setting is out of its valid range."""


class MissingDependencyError(RadiosityError):
    """A native dependency (embreex, xatlas) could not be imported."""


class BakeCancelled(RadiosityError):
    """The user (or a caller's cancel callable) stopped the bake."""
