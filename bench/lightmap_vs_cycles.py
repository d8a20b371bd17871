"""Benchmark: a lightmap bake of the demo room vs Cycles' image bake of the same texels.

Run: ``.venv/bin/python -m bench.lightmap_vs_cycles [--density 64] [--ref-spp 256]
[--out docs/bench_lightmap.md]``

The room (``operators/demo.lightmap_room_scene``: every wall one quad, two boxes, a 0.6 m ceiling
area light) is baked to one shared lightmap at ``--density`` texels/m. Cycles then bakes COMBINED
into an image of the same size through the same UV layer, at several sample counts; the
reference is the mean of two more Cycles bakes at ``--ref-spp`` with different seeds, whose own
noise is estimated from their difference and printed. Error = luminance relative RMSE over every
covered texel. Every figure comes from this run on this machine.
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
import lightmap_oracle  # noqa: E402
from conftest import luminance  # noqa: E402
from bench.cornell_vs_cycles import interpolate_time  # noqa: E402


def rmse(a, b):
    la, lb = luminance(a), luminance(b)
    return float(np.sqrt(np.mean((la - lb) ** 2)) / np.mean(lb))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--density", type=float, default=64.0)
    p.add_argument("--spp", default="16,64,256")
    p.add_argument("--ref-spp", type=int, default=256)
    p.add_argument("--out", default=None, help="also write the table as markdown here")
    p.add_argument("--picture", default=None, help="render the lightmapped room to this PNG")
    args = p.parse_args(argv)
    radiosity_baker.register()
    objects = demo.lightmap_room_scene()
    scene = bpy.context.scene
    t = time.perf_counter()
    report = radiosity_baker.bake(scene, output="LIGHTMAP", lightmap_shared=True,
                                  lightmap_density=args.density,
                                  material_hookup=bool(args.picture))
    ours_seconds = time.perf_counter() - t
    ours = lightmap_oracle.read_image(report.lightmaps[0])
    H, W = ours.shape[:2]
    uv = "RadiosityLightmap"
    mask = np.zeros((H, W), bool)
    for o in objects:
        x, y, _ = lightmap_oracle.texel_world(o, uv, W, H)
        mask[y, x] = True
    if args.picture:
        demo.render_png(scene, args.picture, resolution=512, samples=16)
        radiosity_baker.clear(scene)
        report = radiosity_baker.bake(scene, output="LIGHTMAP", lightmap_shared=True,
                                      lightmap_density=args.density)
    print(f"room at {args.density:g} texels/m: {W}×{H} atlas, {mask.sum()} texels; "
          f"our bake {ours_seconds:.2f} s ({report.seconds.get('lightmap', 0):.2f} s of it "
          "lightmap texels)", flush=True)
    refs = []
    for seed in (101, 202):
        t = time.perf_counter()
        refs.append(lightmap_oracle.bake_image(objects, uv, W, H, args.ref_spp, seed)[mask])
        print(f"reference seed {seed}: {args.ref_spp} spp, {time.perf_counter() - t:.1f} s", flush=True)
    ref = 0.5 * (refs[0] + refs[1])
    ref_noise = rmse(refs[0], refs[1]) / 2.0     # of the mean of two: /√2 of one, /√2 again
    rows = [("ours (default settings)", ours_seconds, rmse(ours[mask], ref))]
    curve = []
    for spp in [int(s) for s in args.spp.split(",")]:
        t = time.perf_counter()
        img = lightmap_oracle.bake_image(objects, uv, W, H, spp, seed=0)
        sec = time.perf_counter() - t
        err = rmse(img[mask], ref)
        rows.append((f"Cycles {spp} spp", sec, err))
        curve.append((sec, err))
        print(f"Cycles {spp} spp: {sec:.1f} s, error {err:.2%}", flush=True)
    lines = [f"Lightmap of the demo room at {args.density:g} texels/m ({W}×{H}, {mask.sum()} "
             f"texels), reference Cycles 2 × {args.ref_spp} spp (its own noise ≈ {ref_noise:.2%}).",
             "", "| bake | seconds | luminance rel. RMSE |", "|---|---|---|"]
    lines += [f"| {n} | {s:.2f} | {e:.2%} |" for n, s, e in rows]
    e_ours = rows[0][2]
    t_eq = interpolate_time(curve, e_ours)
    if t_eq is None and curve:
        # Beyond the measured curve: Cycles' error falls as 1/√spp above the reference noise.
        sec, err = max(curve)
        var = max(err ** 2 - ref_noise ** 2, 1e-12)
        want = max(e_ours ** 2 - ref_noise ** 2, 1e-12)
        t_eq = sec * var / want
        how = "extrapolated (error² − noise² ∝ 1/spp)"
    else:
        how = "interpolated"
    lines += ["", f"Cycles reaches our error ({e_ours:.2%}) in about {t_eq:.1f} s ({how}): "
              f"{t_eq / ours_seconds:.1f}× our bake time."]
    text = "\n".join(lines)
    print(text)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text + "\n")


if __name__ == "__main__":
    main()
