"""Benchmark: daylight through a window, with and without a portal, against Cycles.

Run: ``.venv/bin/python -m bench.daylight [--ref-spp 256] [--world-samples 64 256 1024]``

The scene is :func:`core.demo_scenes.window_room` (3 × 3 × 2.4 m, a 1 × 1 m opening) under a
uniform white World of strength 1. The reference is Cycles' radiance at every corner (the
image-bake oracle of ``tests/cycles_oracle.py``, ``--ref-spp`` samples per texel × 2 seeds, with a
portal in the opening: Cycles is unbiased either way, the portal lowers its noise), cached in
``bench/.cache``. Our bakes: with a portal light (the opening's light sampled by its exact form
factor and ``light_samples`` shadow rays); the default, where the opening is found in the wall
and sampled as a portal (``core.portals``); and with no portal at several ``world_samples``
(the sky found by cosine-weighted rays). Printed per run: wall time, luminance relative RMSE
over every corner, the same corrected for the reference's noise, and the run's rays.
"""
import argparse
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))

import bpy  # noqa: E402

import radiosity_baker  # noqa: E402
from radiosity_baker.operators import demo  # noqa: E402
import cycles_oracle  # noqa: E402
from conftest import corner_radiance, relative_rmse  # noqa: E402

CACHE = os.path.join(HERE, ".cache")


def window(portal):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    demo.uniform_world(scene)
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    return demo.window_objects(6, portal=portal)


def stacked(objects, values):
    return np.concatenate([values[o.name] for o in objects])


def reference(spp):
    os.makedirs(CACHE, exist_ok=True)
    path = os.path.join(CACHE, f"window_ref{spp}.npz")
    if not os.path.exists(path):
        print(f"reference: Cycles {spp} spp/texel × 2 seeds (cached in {path}) ...", flush=True)
        objects = window(portal=True)
        a = stacked(objects, cycles_oracle.bake_corner_radiance(objects, spp, seed=21))
        b = stacked(objects, cycles_oracle.bake_corner_radiance(objects, spp, seed=22))
        np.savez(path, a=a, b=b)
    data = np.load(path)
    return 0.5 * (data["a"] + data["b"]), relative_rmse(data["a"], data["b"]) / 2


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref-spp", type=int, default=256)
    ap.add_argument("--world-samples", type=int, nargs="+", default=[64, 256, 1024])
    args = ap.parse_args(argv)
    ref, noise = reference(args.ref_spp)
    print(f"Reference noise σ = {noise:.2%}")
    print("| run | seconds | error | corrected | rays |")
    print("|---|---:|---:|---:|---:|")
    runs = ([("portal light", True, {}), ("opening found in the wall (default)", False, {})]
            + [(f"no portal (Find Windows off), {n} world samples", False,
                {"world_samples": n, "auto_portals": False}) for n in args.world_samples])
    for label, portal, kw in runs:
        objects = window(portal)
        t = time.perf_counter()
        report = radiosity_baker.bake(side_output="FRONT", **kw)
        seconds = time.perf_counter() - t
        values = stacked(objects, {o.name: corner_radiance(o) for o in objects})
        err = relative_rmse(values, ref)
        corr = float(np.sqrt(max(err * err - noise * noise, 0.0)))
        print(f"| {label} | {seconds:.2f} | {err:.2%} | {corr:.2%} | {report.rays / 1e6:.1f} M |",
              flush=True)


if __name__ == "__main__":
    main()
