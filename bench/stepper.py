"""Benchmark: how responsive the modal bake can be — the time of each step of the stepper
(api.BakeJob) and of each live-preview write, on the demo scenes.

Run: ``.venv/bin/python -m bench.stepper``

The modal operator works ``_TICK_WORK`` = 0.1 s per timer tick but cannot split a step, so the
longest step is how long Blender's UI can stall between two events.
"""
import time

import bpy
import numpy as np

import radiosity_baker
from radiosity_baker.core import demo_scenes
from radiosity_baker.operators import api, demo


def shadow_room():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    demo.black_world(bpy.context.scene)
    specs, materials = demo_scenes.shadow_room()
    demo.build_specs(specs, materials)


SCENES = {
    "Cornell box, colour attributes": (lambda: demo.cornell_scene(), {}),
    "shadow room, colour attributes": (shadow_room, {}),
    "shadow room, refined copies": (shadow_room, {"output": "REFINED_COPY"}),
    "lightmap room, lightmaps at 32 texels/m": (demo.lightmap_room_scene,
                                                {"output": "LIGHTMAP"}),
}


def main():
    radiosity_baker.register()
    print("| scene and output | total s | steps | median step s | longest step s | "
          "preview writes | longest preview s |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, (build, options) in SCENES.items():
        build()
        t0 = time.perf_counter()
        job = api.BakeJob(None, **options)
        steps, previews = [], []
        while True:
            t = time.perf_counter()
            more = job.step()
            steps.append(time.perf_counter() - t)
            if not more:
                break
            t = time.perf_counter()
            if job.preview():
                previews.append(time.perf_counter() - t)
        job.finish()
        total = time.perf_counter() - t0
        print(f"| {name} | {total:.2f} | {len(steps)} | {np.median(steps):.3f} | "
              f"{max(steps):.3f} | {len(previews)} | {max(previews, default=0.0):.3f} |",
              flush=True)


if __name__ == "__main__":
    main()
