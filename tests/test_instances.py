"""Instanced furniture: collection instances export the same world geometry as real copies,
reading the shared mesh once (bench/instances.py prints the time and memory)."""
import numpy as np

import bpy

from radiosity_baker.operators import adapter

from bench.instances import hall


def _exported():
    export = adapter.export_scene(bpy.context)
    geo = export.scene.geometry
    corners = geo.vertices[np.maximum(geo.faces, 0)]          # (f, 4, 3)
    corners = np.where((geo.faces >= 0)[..., None], corners, np.nan)
    key = np.round(np.nan_to_num(corners, nan=-1e9).reshape(len(corners), -1), 6)
    return export, key[np.lexsort(key.T[::-1])]


def test_collection_instances_export_like_copies():
    n, per_chair = hall(12, 10, instanced=True)
    inst, inst_faces = _exported()
    # Instances take part in the light but are not written to (their mesh is shared).
    assert not any(obj.name.startswith("Chair") for _, obj in inst.targets)
    hall(12, 10, instanced=False)
    copies, copy_faces = _exported()
    assert inst.scene.geometry.n_faces == copies.scene.geometry.n_faces
    assert np.allclose(inst_faces, copy_faces, atol=1e-5)
    names = inst.scene.geometry.object_names
    assert sum(name.endswith("/Chair") for name in names) == n
