"""Shared fixtures: a fresh Blender file per test, helpers to read results."""
import hashlib
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))

bpy = pytest.importorskip("bpy")  # the core tests run without Blender too


@pytest.fixture
def fresh_blend():
    """An empty factory-settings file with the add-on registered; unregistered afterwards."""
    import radiosity_baker
    bpy.ops.wm.read_factory_settings(use_empty=True)
    radiosity_baker.register()
    yield bpy.context.scene
    radiosity_baker.unregister()


def baked_office_core(visibility_samples):
    """The core office (``demo_scenes.office`` with its lamp, no Blender) baked by ray
    gathering with its cache kept: (scene, result); close ``result.cache`` after."""
    from radiosity_baker.core import BakeSettings
    from radiosity_baker.core import demo_scenes as ds
    from radiosity_baker.core.pipeline import bake_steps
    from radiosity_baker.core.steps import drive
    scene = ds.to_scene(*ds.office(), ds.office_lamp())
    settings = BakeSettings(solver="RAY_GATHER", visibility_samples=visibility_samples)
    return scene, drive(bake_steps(scene, settings, keep_cache=True))


def vertex_radiance(blender_object, name="Radiosity"):
    """(n_vertices, 3): mean over each vertex's corners of a CORNER colour attribute."""
    mesh = blender_object.data
    attr = mesh.color_attributes[name]
    rgba = np.zeros(len(attr.data) * 4, np.float32)
    attr.data.foreach_get("color", rgba)
    rgba = rgba.reshape(-1, 4)[:, :3].astype(np.float64)
    vi = np.zeros(len(mesh.loops), np.int64)
    mesh.loops.foreach_get("vertex_index", vi)
    sums = np.zeros((len(mesh.vertices), 3))
    np.add.at(sums, vi, rgba)
    return sums / np.maximum(np.bincount(vi, minlength=len(mesh.vertices)), 1)[:, None]


def corner_radiance(blender_object, name="Radiosity"):
    """(n_loops, 3): a CORNER colour attribute's RGB."""
    attr = blender_object.data.color_attributes[name]
    rgba = np.zeros(len(attr.data) * 4, np.float32)
    attr.data.foreach_get("color", rgba)
    return rgba.reshape(-1, 4)[:, :3].astype(np.float64)


def luminance(rgb):
    return np.asarray(rgb) @ np.array([0.2126, 0.7152, 0.0722])


def relative_rmse(ours, ref):
    """Luminance RMSE over all samples divided by the reference's mean luminance."""
    a, b = luminance(ours), luminance(ref)
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.mean(b))


def blend_hash():
    """A hash of every mesh's geometry and attributes, UV maps and material node trees."""
    h = hashlib.sha256()
    for mesh in sorted(bpy.data.meshes, key=lambda m: m.name):
        h.update(mesh.name.encode())
        co = np.zeros(len(mesh.vertices) * 3, np.float32)
        mesh.vertices.foreach_get("co", co)
        h.update(co.tobytes())
        for attr in sorted(mesh.attributes, key=lambda a: a.name):
            h.update(f"{attr.name}:{attr.domain}:{attr.data_type}".encode())
            if attr.data_type in ("FLOAT_COLOR", "BYTE_COLOR"):
                buf = np.zeros(len(attr.data) * 4, np.float32)
                attr.data.foreach_get("color", buf)
                h.update(buf.tobytes())
        for uv in mesh.uv_layers:
            buf = np.zeros(len(uv.data) * 2, np.float32)
            uv.data.foreach_get("uv", buf)
            h.update(uv.name.encode() + buf.tobytes())
        h.update(repr(sorted(mesh.keys())).encode())
    for mat in sorted(bpy.data.materials, key=lambda m: m.name):
        h.update(mat.name.encode())
        if mat.node_tree:
            for n in sorted(mat.node_tree.nodes, key=lambda n: n.name):
                h.update(f"{n.name}:{n.bl_idname}:{getattr(n, 'is_active_output', '')}".encode())
        h.update(repr(sorted(mat.keys())).encode())
    h.update(repr(sorted(o.name for o in bpy.data.objects)).encode())
    return h.hexdigest()


def _idprops(idblock):
    """The custom properties of an ID as plain data."""
    out = {}
    for key in idblock.keys():
        value = idblock[key]
        out[key] = value.to_dict() if hasattr(value, "to_dict") else (
            list(value) if hasattr(value, "__len__") and not isinstance(value, str) else value)
    return repr(sorted(out.items()))


def full_state_hash():
    """:func:`blend_hash` and more: custom property values, active and render colour
    attributes, every image's name, size, settings and pixels, objects' material slots."""
    h = hashlib.sha256(blend_hash().encode())
    for mesh in sorted(bpy.data.meshes, key=lambda m: m.name):
        attrs = mesh.color_attributes
        render = attrs.render_color_index
        render = attrs[render].name if 0 <= render < len(attrs) else None
        h.update(f"{mesh.name}:{attrs.active_color_name}:{attrs.default_color_name}:{render}:"
                 f"{mesh.uv_layers.active.name if mesh.uv_layers.active else ''}:"
                 f"{_idprops(mesh)}".encode())
    for mat in sorted(bpy.data.materials, key=lambda m: m.name):
        h.update(_idprops(mat).encode())
    for img in sorted(bpy.data.images, key=lambda i: i.name):
        h.update(f"{img.name}:{tuple(img.size)}:{img.filepath}:{img.colorspace_settings.name}:"
                 f"{img.packed_file is not None}".encode())
        if img.has_data:
            buf = np.zeros(img.size[0] * img.size[1] * img.channels, np.float32)
            img.pixels.foreach_get(buf)
            h.update(buf.tobytes())
    for obj in sorted(bpy.data.objects, key=lambda o: o.name):
        h.update(f"{obj.name}:{[(s.link, s.material.name if s.material else None) for s in obj.material_slots]}"
                 f":{_idprops(obj)}".encode())
    return h.hexdigest()
