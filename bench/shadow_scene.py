"""The shadow scene of the benchmarks: boxes on a floor under a small lamp, with a Cycles reference
baked on a very dense copy of the floor, and our result sampled at that copy's vertices.

Used by ``bench/adaptive_vs_uniform.py`` and ``bench/form_factor_methods.py``.
"""
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))

import bpy  # noqa: E402

from radiosity_baker.core import demo_scenes  # noqa: E402
from radiosity_baker.core.demo_scenes import grid_quad  # noqa: E402
from radiosity_baker.operators import adapter, demo  # noqa: E402
import cycles_oracle  # noqa: E402

DENSE = 48  # dense floor: 48 × 48 quads (6.25 cm) for the reference


def build():
    """A fresh file with the shadow room and a hidden dense floor; returns (coarse, dense)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    specs, mats = demo_scenes.shadow_room()
    objects = demo.build_specs(specs, mats)
    coarse = next(o for o in objects if o.name == "Floor")
    v, f = grid_quad([(0, 0, 0), (3, 0, 0), (3, 3, 0), (0, 3, 0)], DENSE, DENSE)
    dense = demo.mesh_object("FloorDense", v, f, coarse.data.materials[0])
    dense.hide_render = True
    demo.black_world(bpy.context.scene)
    bpy.context.scene.render.engine = "CYCLES"
    bpy.context.scene.cycles.device = "CPU"
    return coarse, dense


def dense_points(dense):
    co = np.empty(len(dense.data.vertices) * 3)
    dense.data.vertices.foreach_get("co", co)
    return co.reshape(-1, 3)


def outside_boxes(points):
    """Dense points not under a box (both renderers give 0 there)."""
    keep = np.ones(len(points), bool)
    for spec in demo_scenes.shadow_room()[0]:
        if spec.name.startswith("Box"):
            lo, hi = spec.vertices.min(0), spec.vertices.max(0)
            inside = ((points[:, 0] >= lo[0]) & (points[:, 0] <= hi[0]) & (points[:, 1] >= lo[1])
                      & (points[:, 1] <= hi[1]))
            keep &= ~inside
    return keep


def reference(coarse, dense, spp, cache=None, seed=0):
    """(n_dense_vertices, 3) Cycles radiance at the dense floor's vertices (mean of their loops)."""
    if cache and os.path.exists(cache):
        return np.load(cache)["ref"]
    coarse.hide_render, dense.hide_render = True, False
    loops = cycles_oracle.bake_corner_radiance([dense], samples=spp, seed=seed)["FloorDense"]
    coarse.hide_render, dense.hide_render = False, True
    lv = np.empty(len(dense.data.loops), np.int64)
    dense.data.loops.foreach_get("vertex_index", lv)
    n = len(dense.data.vertices)
    ref = np.stack([np.bincount(lv, loops[:, c], minlength=n) for c in range(3)], 1)
    ref /= np.maximum(np.bincount(lv, minlength=n), 1)[:, None]
    if cache:
        np.savez(cache, ref=ref)
    return ref


def export():
    """The core scene Radiosity Baker sees (the coarse floor)."""
    return adapter.export_scene(bpy.context, False).scene


def floor_faces_of(scene, points):
    """The coarse floor face holding each point (floor faces are an axis-aligned grid)."""
    geo = scene.geometry
    k = geo.object_names.index("Floor")
    faces = np.flatnonzero(geo.face_object == k)
    c = geo.corners()[faces]
    lo, hi = c.min(axis=1), c.max(axis=1)
    inside = ((points[:, None, 0] >= lo[None, :, 0] - 1e-9) & (points[:, None, 0] <= hi[None, :, 0] + 1e-9)
              & (points[:, None, 1] >= lo[None, :, 1] - 1e-9) & (points[:, None, 1] <= hi[None, :, 1] + 1e-9))
    return faces[np.argmax(inside, axis=1)]


def reference_noise(coarse, dense, spp, cache_a, cache_b):
    """Relative RMSE between two reference bakes of different seeds, / √2: one bake's noise."""
    a = reference(coarse, dense, spp, cache_a, seed=0)
    b = reference(coarse, dense, spp, cache_b, seed=1)
    keep = outside_boxes(dense_points(dense))
    return luminance_error(a, b, keep) / np.sqrt(2.0)


def luminance_error(ours, ref, keep):
    lum = np.array([0.2126, 0.7152, 0.0722])
    a, b = ours[keep] @ lum, ref[keep] @ lum
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.mean(b))
