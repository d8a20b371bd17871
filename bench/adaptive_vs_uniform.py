"""Benchmark: adaptive subdivision vs uniform meshes on the shadow scene, against Cycles.

Run: ``.venv/bin/python -m bench.adaptive_vs_uniform [--ref-spp 256] [--out docs/bench_adaptive.md]``

Scene: ``core.demo_scenes.shadow_room`` — two boxes on the floor of a closed room under a small
lamp (sharp shadows, contact lines). Error: luminance relative RMSE at the 49² vertices of a dense
copy of the floor against a Cycles bake of that dense floor (tests/cycles_oracle.py), excluding the
points under the boxes. Elements: side-0 elements of the whole scene. Every figure comes from
this run on this machine.
"""
import argparse
import time

import numpy as np

from bench import shadow_scene
from radiosity_baker.core.pipeline import bake_scene
from radiosity_baker.core.settings import BakeSettings

PATCH = 0.8
UNIFORM = [0.4, 0.2, 0.1, 0.05]
ADAPTIVE = [(0.4, 1), (0.4, 2), (0.4, 3), (0.4, 4), (0.2, 2), (0.2, 3)]


def run(scene, points, faces, keep, ref, **kw):
    t = time.perf_counter()
    result = bake_scene(scene, BakeSettings(patch_size=PATCH, element_output=True, **kw))
    seconds = time.perf_counter() - t
    # Face indices of the validated scene the bake used (validation may reorder faces).
    faces = shadow_scene.floor_faces_of(result.scene, points)
    err = shadow_scene.luminance_error(result.radiance_at(faces, points), ref, keep)
    levels = np.bincount(result.hierarchy.leaves.level.astype(np.int64))
    return dict(elements=result.hierarchy.n_elements // 2, seconds=seconds, error=err,
                levels=levels.tolist())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref-spp", type=int, default=256)
    ap.add_argument("--ref-cache", help="reuse (or store) the reference in this .npz")
    ap.add_argument("--out", help="also write the table to this markdown file")
    ap.add_argument("--plot", help="also write error vs elements as a PNG here")
    ap.add_argument("--noise-cache", help="a second reference (seed 1) in this .npz (baked if "
                    "missing): the reference becomes the mean of both and its noise is printed")
    args = ap.parse_args(argv)

    import radiosity_baker
    radiosity_baker.register()
    coarse, dense = shadow_scene.build()
    points = shadow_scene.dense_points(dense)
    keep = shadow_scene.outside_boxes(points)
    t = time.perf_counter()
    ref = shadow_scene.reference(coarse, dense, args.ref_spp, args.ref_cache)
    ref_s = time.perf_counter() - t
    noise = None
    if args.noise_cache:
        # Reference = the mean of two seeds; its noise is half their difference.
        noise = shadow_scene.reference_noise(coarse, dense, args.ref_spp, args.ref_cache,
                                             args.noise_cache) / np.sqrt(2.0)
        ref = 0.5 * (ref + shadow_scene.reference(coarse, dense, args.ref_spp, args.noise_cache, seed=1))
    scene = shadow_scene.export()
    faces = shadow_scene.floor_faces_of(scene, points)

    rows = []
    for e in UNIFORM:
        rows.append(("uniform", e, 0, run(scene, points, faces, keep, ref, element_size=e, max_depth=0)))
        print(rows[-1], flush=True)
    for e, d in ADAPTIVE:
        rows.append(("adaptive", e, d, run(scene, points, faces, keep, ref, element_size=e, max_depth=d)))
        print(rows[-1], flush=True)

    lines = [f"Shadow scene, error vs Cycles {args.ref_spp} spp on a {shadow_scene.DENSE}² dense "
             f"floor (reference bake {ref_s:.0f} s; ≈0 when cached), patch size {PATCH} m."
             + (f" Reference: the mean of two seeds; its own noise {noise:.2%} (half their "
                "difference), included in every error below." if noise is not None else ""),
             "",
             "| mesh | element size (m) | max depth | elements | elements per level | time (s) | error |",
             "|---|---|---|---|---|---|---|"]
    for kind, e, d, r in rows:
        lines.append(f"| {kind} | {e} | {d} | {r['elements']} | {r['levels']} | {r['seconds']:.1f} | "
                     f"{r['error']:.2%} |")
    lines.append("")
    for kind, e, d, r in rows:
        if kind != "uniform":
            continue
        better = [(x[3]["elements"], x) for x in rows if x[0] == "adaptive" and x[3]["error"] <= r["error"]]
        if better:
            n, best = min(better, key=lambda t: t[0])
            lines.append(f"- Uniform {e} m ({r['elements']} elements, {r['error']:.2%}): adaptive "
                         f"{best[1]} m depth {best[2]} reaches {best[3]['error']:.2%} with {n} elements "
                         f"(uniform / adaptive elements: {r['elements'] / n:.2f}).")
        else:
            lines.append(f"- Uniform {e} m ({r['elements']} elements, {r['error']:.2%}): no adaptive "
                         "setting here reaches its error.")
    text = "\n".join(lines)
    print(text)
    if args.plot:
        from bench.plot import loglog_panels
        series = {"UNIFORM": [(r["elements"], r["error"]) for k, e, d, r in rows if k == "uniform"]}
        for base in sorted({e for k, e, d, r in rows if k == "adaptive"}, reverse=True):
            series[f"ADAPTIVE FROM {base} M"] = [(r["elements"], r["error"]) for k, e, d, r in rows
                                                 if k == "adaptive" and e == base]
        loglog_panels(args.plot, [("SHADOW SCENE FLOOR VS CYCLES", series)], "ELEMENTS")
    if args.out:
        with open(args.out, "w") as fh:
            fh.write("# Adaptive subdivision vs uniform meshes\n\nMeasured by `bench/adaptive_vs_uniform.py`.\n\n"
                     + text + "\n")


if __name__ == "__main__":
    main()
