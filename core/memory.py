"""How much memory a bake will take, told before it takes it.

An element size far too small for the scene (a typo, a 10 km ground plane under a room) used to
end in a ``MemoryError`` deep in the hierarchy or the ray table, or in the machine swapping for
minutes. The bake now estimates its peak from the element count the sizes give and refuses,
with the figure and the smallest element size that fits, before any of it is allocated.
"""
import os

import numpy as np

from .errors import InvalidSettingsError

#: Peak bytes per element (one side), at 16 visibility samples: the default bake of the Cornell
#: box measured 35 kB per receiver side from 1 800 to 18 000 elements (the ray table's entries
#: most of it), receivers ≈ 1.2 × elements; rounded up.
BYTES_PER_ELEMENT = 48_000
#: Elements per face area / element², beyond the uniform count (patch edges, adaptive levels,
#: imprinted outlines): 1.4 on the Cornell box at 12.5 mm.
ELEMENT_FACTOR = 1.5
#: The share of the machine's memory a bake may plan to use.
MEMORY_SHARE = 0.8


def physical_memory():
    """Bytes of physical memory, or None where the platform does not say."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        pass
    try:  # Windows
        import ctypes

        class _Status(ctypes.Structure):
            _fields_ = [("length", ctypes.c_ulong), ("load", ctypes.c_ulong),
                        ("total", ctypes.c_ulonglong), ("avail", ctypes.c_ulonglong),
                        ("page_total", ctypes.c_ulonglong), ("page_avail", ctypes.c_ulonglong),
                        ("virtual_total", ctypes.c_ulonglong),
                        ("virtual_avail", ctypes.c_ulonglong), ("extended", ctypes.c_ulonglong)]
        status = _Status()
        status.length = ctypes.sizeof(_Status)
        if ctypes.windll.kernel32.GlobalMemoryStatusEx(ctypes.byref(status)):
            return int(status.total)
    except (AttributeError, OSError, ImportError):
        pass
    return None


def estimated_elements(geometry, element_size):
    """About how many elements (one side) faces of ``geometry`` make at ``element_size``."""
    _, area = geometry.face_normals_and_areas()
    return float(ELEMENT_FACTOR * np.maximum(1.0, area / element_size ** 2).sum())


def estimated_bytes(geometry, element_size, visibility_samples):
    """About the bake's peak bytes (see :data:`BYTES_PER_ELEMENT`)."""
    scale = max(1.0, visibility_samples / 16.0)
    return estimated_elements(geometry, element_size) * BYTES_PER_ELEMENT * scale


def _gb(n):
    return f"{n / 2 ** 30:,.1f} GB" if n < 2 ** 40 else f"{n / 2 ** 40:,.1f} TB"


def check_memory(geometry, element_size, visibility_samples, available=None):
    """Raise :class:`InvalidSettingsError` when the bake would need more than
    :data:`MEMORY_SHARE` of ``available`` bytes (default: the machine's memory), naming the
    estimate and the smallest element size that fits."""
    available = physical_memory() if available is None else available
    if not available:
        return
    need = estimated_bytes(geometry, element_size, visibility_samples)
    room = MEMORY_SHARE * available
    if need <= room:
        return
    # Elements go as 1/size² while faces are larger than an element.
    fits = element_size * float(np.sqrt(need / room)) * 1.05
    raise InvalidSettingsError(
        f"Element size {element_size:.4g} gives about {estimated_elements(geometry, element_size):,.0f} "
        f"elements, which need about {_gb(need)} of memory (this machine has {_gb(available)}): "
        f"raise the element size to {fits:.3g} or more (Quality › Element Size, or "
        "--element-size); nothing was baked")
