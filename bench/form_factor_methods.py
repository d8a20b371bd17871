"""Benchmark: each form-factor method inside the solver, on the Cornell box and the shadow scene.

Run: ``.venv/bin/python -m bench.form_factor_methods [--ref-spp 256] [--out docs/bench_methods.md]``

Error: luminance relative RMSE against Cycles — on the Cornell box at every face corner (the
attribute output), on the shadow scene at the vertices of a dense copy of the floor (element
output, see bench/shadow_scene.py). Time: the whole bake. Every figure comes from this run on this
machine; the closed-form comparison of the methods is ``bench/form_factors.py``.
"""
import argparse
import os
import time

import numpy as np

from bench import shadow_scene
from radiosity_baker.core.pipeline import bake_scene
from radiosity_baker.core.settings import BakeSettings

SETTINGS = [
    ("HYBRID", dict(visibility_samples=4)),
    ("HYBRID", dict(visibility_samples=16)),
    ("HEMICUBE", dict(hemicube_resolution=16)),
    ("HEMICUBE", dict(hemicube_resolution=64)),
    ("HEMICUBE", dict(hemicube_resolution=128)),
    ("MONTE_CARLO", dict(visibility_samples=4)),
    ("MONTE_CARLO", dict(visibility_samples=16)),
    ("MONTE_CARLO", dict(visibility_samples=64)),
]


def cornell(ref_spp, cache):
    import bpy  # noqa: F401
    import cycles_oracle
    from conftest import corner_radiance, relative_rmse
    import radiosity_baker
    from radiosity_baker.operators import demo
    objects = demo.cornell_scene(resolution=8)
    names = [o.name for o in objects if o.name != "Light"]
    if cache and os.path.exists(cache):
        data = np.load(cache)
        ref = {n: data[n] for n in names}
    else:
        ref = cycles_oracle.bake_corner_radiance(objects, samples=ref_spp)
        if cache:
            np.savez(cache, **{n: ref[n] for n in names})
    rows = []
    for method, kw in SETTINGS:
        t = time.perf_counter()
        radiosity_baker.bake(form_factor_method=method, **kw)
        dt = time.perf_counter() - t
        ours = np.concatenate([corner_radiance(o) for o in objects if o.name != "Light"])
        theirs = np.concatenate([ref[n] for n in names])
        rows.append((method, kw, dt, relative_rmse(ours, theirs)))
        print("cornell", rows[-1], flush=True)
    return rows


def shadow(ref_spp, cache):
    coarse, dense = shadow_scene.build()
    points = shadow_scene.dense_points(dense)
    keep = shadow_scene.outside_boxes(points)
    ref = shadow_scene.reference(coarse, dense, ref_spp, cache)
    scene = shadow_scene.export()
    faces = shadow_scene.floor_faces_of(scene, points)
    rows = []
    for method, kw in SETTINGS:
        t = time.perf_counter()
        r = bake_scene(scene, BakeSettings(form_factor_method=method, element_size=0.2, patch_size=0.8,
                                           max_depth=2, element_output=True, **kw))
        dt = time.perf_counter() - t
        faces = shadow_scene.floor_faces_of(r.scene, points)   # the validated scene's indices
        rows.append((method, kw, dt, shadow_scene.luminance_error(r.radiance_at(faces, points), ref, keep)))
        print("shadow", rows[-1], flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref-spp", type=int, default=256)
    ap.add_argument("--cornell-cache")
    ap.add_argument("--shadow-cache")
    ap.add_argument("--out")
    ap.add_argument("--plot", help="also write error vs time per method as a PNG here")
    args = ap.parse_args(argv)
    import radiosity_baker
    radiosity_baker.register()
    c = cornell(args.ref_spp, args.cornell_cache)
    s = shadow(args.ref_spp, args.shadow_cache)
    lines = [f"Error: luminance relative RMSE vs Cycles {args.ref_spp} spp. Cornell box: default "
             "settings otherwise, every face corner. Shadow scene: element 0.2 m, patch 0.8 m, depth 2, "
             "dense-floor vertices.", "",
             "| method | setting | Cornell time (s) | Cornell error | shadow time (s) | shadow error |",
             "|---|---|---|---|---|---|"]
    for (m, kw, ct, ce), (_, _, st, se) in zip(c, s):
        setting = ", ".join(f"{k}={v}" for k, v in kw.items())
        lines.append(f"| {m} | {setting} | {ct:.1f} | {ce:.2%} | {st:.1f} | {se:.2%} |")
    text = "\n".join(lines)
    print(text)
    if args.plot:
        from bench.plot import loglog_panels
        panels = []
        for title, rows in (("CORNELL BOX", c), ("SHADOW SCENE", s)):
            series = {}
            for m, kw, t, e in rows:
                series.setdefault(m.replace("_", " "), []).append((t, e))
            panels.append((title, {k: sorted(v) for k, v in series.items()}))
        loglog_panels(args.plot, panels, "TIME (S)")
    if args.out:
        with open(args.out, "w") as fh:
            fh.write("# Form-factor methods in the solver\n\nMeasured by `bench/form_factor_methods.py`.\n\n"
                     + text + "\n")


if __name__ == "__main__":
    main()
