"""Benchmark: exporting a hall of 200 instanced chairs, against 200 real copies.

Run: ``.venv/bin/python -m bench.instances [--chairs 200] [--bake]``

The chair (seat, back, four legs: 6 closed boxes, ``--resolution`` cells per metre) is one
object in its own collection; the hall (a 30 × 20 × 4 m room, two 2 m area lights) holds it
either as ``--chairs`` collection-instance empties or as that many full copies of the object
(each with its own mesh). Printed per variant: the export's wall time, its peak memory (resident
memory above what the process held before, sampled every 5 ms), faces exported, and with
``--bake`` the whole bake's time. The export reads each instanced mesh once
(:func:`operators.adapter.export_scene`); copies are read one by one.
"""
import argparse
import math
import time

import bpy
import numpy as np

import radiosity_baker
from radiosity_baker.core import demo_scenes as ds
from radiosity_baker.operators import adapter, demo

from bench.speed import PeakMemory

CHAIR_MATERIALS = {"Wall": ((0.7, 0.7, 0.7), (0.0, 0.0, 0.0)),
                   "Blue": ((0.15, 0.25, 0.6), (0.0, 0.0, 0.0))}


def chair_specs(resolution):
    """Seat, back and four legs of one chair at the origin, as MeshSpecs."""
    out = [ds.box_mesh("Seat", (-0.22, -0.22, 0.42), (0.22, 0.22, 0.47), "Blue", resolution),
           ds.box_mesh("Back", (-0.22, 0.18, 0.47), (0.22, 0.22, 0.95), "Blue", resolution)]
    for i, (x, y) in enumerate([(-0.21, -0.21), (0.18, -0.21), (-0.21, 0.18), (0.18, 0.18)]):
        out.append(ds.box_mesh(f"Leg{i}", (x, y, 0.0), (x + 0.03, y + 0.03, 0.42), "Blue",
                               resolution, open_bottom=True))
    return out


def _merged(specs, name):
    verts, faces, off = [], [], 0
    for s in specs:
        verts.append(s.vertices)
        faces.append(s.faces + off)
        off += len(s.vertices)
    return ds.MeshSpec(name, np.concatenate(verts), np.concatenate(faces), specs[0].material)


def hall(chairs, resolution, instanced):
    """Build the hall in a fresh file; returns the number of chairs placed."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    demo.black_world(scene)
    walls = ds.room_walls((30.0, 20.0, 4.0))
    specs = [ds.MeshSpec(n, *ds.grid_quad(c, 12, 8), "Wall") for n, c in walls.items()]
    demo.build_specs(specs, CHAIR_MATERIALS)
    for i, x in enumerate((10.0, 20.0)):
        data = bpy.data.lights.new(f"Lamp{i}", "AREA")
        data.size = 2.0
        data.energy = 4000.0
        lamp = bpy.data.objects.new(f"Lamp{i}", data)
        lamp.location = (x, 10.0, 3.9)
        scene.collection.objects.link(lamp)
    chair_spec = _merged(chair_specs(resolution), "Chair")
    chair = demo.build_specs([chair_spec], {"Blue": CHAIR_MATERIALS["Blue"]})[0]
    cols = int(math.ceil(math.sqrt(chairs * 1.5)))
    spots = [(1.5 + (k % cols) * 27.0 / cols, 1.5 + (k // cols) * 17.0 / (chairs / cols + 1))
             for k in range(chairs)]
    if instanced:
        coll = bpy.data.collections.new("ChairProto")
        scene.collection.objects.unlink(chair)
        coll.objects.link(chair)
        for k, (x, y) in enumerate(spots):
            empty = bpy.data.objects.new(f"Chair{k}", None)
            empty.instance_type = "COLLECTION"
            empty.instance_collection = coll
            empty.location = (x, y, 0.0)
            empty.rotation_euler = (0.0, 0.0, 0.3 * k)
            scene.collection.objects.link(empty)
    else:
        for k, (x, y) in enumerate(spots):
            copy = chair.copy()
            copy.data = chair.data.copy()
            copy.name = f"Chair{k}"
            copy.location = (x, y, 0.0)
            copy.rotation_euler = (0.0, 0.0, 0.3 * k)
            scene.collection.objects.link(copy)
        bpy.data.objects.remove(chair)
    bpy.context.view_layer.update()
    return len(spots), len(chair_spec.faces)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--chairs", type=int, default=200)
    ap.add_argument("--resolution", type=int, default=20)
    ap.add_argument("--bake", action="store_true", help="also bake each variant")
    args = ap.parse_args(argv)
    for instanced in (True, False):
        n, per_chair = hall(args.chairs, args.resolution, instanced)
        with PeakMemory() as mem:
            t = time.perf_counter()
            export = adapter.export_scene(bpy.context)
            seconds = time.perf_counter() - t
        label = "collection instances" if instanced else "separate copies"
        print(f"{n} chairs as {label}: export {seconds:.3f} s, peak {mem.mb:.0f} MB above start, "
              f"{export.scene.geometry.n_faces} faces ({per_chair} per chair), "
              f"{len(bpy.data.meshes)} meshes in the file", flush=True)
        del export
        if args.bake:
            t = time.perf_counter()
            report = radiosity_baker.bake(solver="AUTO", relight="OFF")
            print(f"    bake {time.perf_counter() - t:.1f} s: {report.summary()}", flush=True)


if __name__ == "__main__":
    main()
