"""Small Blender scenes built in the tests (each test starts from a fresh file)."""
import math

import bpy
import numpy as np

from radiosity_baker.core.demo_scenes import grid_quad
from radiosity_baker.operators.demo import black_world, mesh_object, new_material


def room(size=(2.0, 2.0, 1.5), resolution=6, rho=0.6, window=None, names=None):
    """A closed box room (faces inward), each wall its own grid object; returns the objects.

    window : (x0, x1, y0, y1) in the ceiling to leave open (a hole for a sun), or None.
    """
    sx, sy, sz = size
    mat = new_material("Wall", (rho, rho, rho))
    walls = {
        "Floor": [(0, 0, 0), (sx, 0, 0), (sx, sy, 0), (0, sy, 0)],
        "Front": [(0, 0, 0), (0, 0, sz), (sx, 0, sz), (sx, 0, 0)],
        "Back": [(0, sy, 0), (sx, sy, 0), (sx, sy, sz), (0, sy, sz)],
        "Left": [(0, 0, 0), (0, sy, 0), (0, sy, sz), (0, 0, sz)],
        "Right": [(sx, 0, 0), (sx, 0, sz), (sx, sy, sz), (sx, sy, 0)],
    }
    objects = [mesh_object(n, *grid_quad(c, resolution, resolution), mat) for n, c in walls.items()]
    if window is None:
        objects.append(mesh_object("Ceiling", *grid_quad([(0, 0, sz), (0, sy, sz), (sx, sy, sz),
                                                          (sx, 0, sz)], resolution, resolution), mat))
    else:
        x0, x1, y0, y1 = window
        xs, ys = (0.0, x0, x1, sx), (0.0, y0, y1, sy)
        parts = []
        off = 0
        verts, faces = [], []
        for a in range(3):
            for b in range(3):
                if a == 1 and b == 1:
                    continue
                v, f = grid_quad([(xs[a], ys[b], sz), (xs[a], ys[b + 1], sz), (xs[a + 1], ys[b + 1], sz),
                                  (xs[a + 1], ys[b], sz)], 2, 2)
                verts.append(v)
                faces.append(f + off)
                off += len(v)
        objects.append(mesh_object("Ceiling", np.concatenate(verts), np.concatenate(faces), mat))
    black_world(bpy.context.scene)
    return objects


def add_light(kind, location, rotation=(0.0, 0.0, 0.0), **props):
    data = bpy.data.lights.new(kind.title(), kind)
    for k, v in props.items():
        setattr(data, k, v)
    obj = bpy.data.objects.new(kind.title(), data)
    obj.location = location
    obj.rotation_euler = rotation
    bpy.context.scene.collection.objects.link(obj)
    return obj
