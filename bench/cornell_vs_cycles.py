"""Benchmark: the Cornell box, our bake at several settings vs Cycles at several sample counts.

Run: ``.venv/bin/python bench/cornell_vs_cycles.py [--ref-spp 512] [--out docs/bench_cornell.md]``

Every figure comes from this run on this machine. Error = luminance relative RMSE over every face
corner against a high-sample Cycles reference (the mean of two seeds; its own noise is estimated
from their difference and printed). Cycles is timed two ways: the oracle bake used for the error
(an image bake, 10 texels per corner, tests/cycles_oracle.py) and Cycles' own bake to colour
attributes at the same samples per corner (its values are wrong on Blender 5.x, see
shared/docs/blender-notes.md, so only its time is shown).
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

SETTINGS = {
    "preview": dict(element_size=0.08, unshot_threshold=0.03, visibility_samples=4),
    "default": dict(),
    "fine": dict(element_size=0.032, unshot_threshold=0.005),
}


def scene():
    """A fresh file with the Cornell box (the add-on stays registered across files)."""
    return demo.cornell_scene(resolution=8)


def stack(values, objects):
    return np.concatenate([values[o.name] for o in objects if o.name != "Light"])


def cycles_vertex_bake_seconds(objects, spp):
    """Wall time of Cycles' own COMBINED bake to colour attributes (triangulated copies), with
    the oracle's unbiased settings (no adaptive sampling: it would stop the bake early)."""
    sc = bpy.context.scene
    cycles_oracle.cycles_settings(sc, spp)
    copies = []
    for o in objects:
        mesh = cycles_oracle._triangulated(o)
        mesh.color_attributes.new("CyclesBake", "FLOAT_COLOR", "CORNER")
        mesh.color_attributes.active_color = mesh.color_attributes["CyclesBake"]
        c = bpy.data.objects.new(o.name + "_vc", mesh)
        c.matrix_world = o.matrix_world
        sc.collection.objects.link(c)
        copies.append(c)
        o.hide_render = True
    for o in sc.objects:
        o.select_set(o in copies)
    bpy.context.view_layer.objects.active = copies[0]
    t = time.perf_counter()
    bpy.ops.object.bake(type="COMBINED", target="VERTEX_COLORS")
    seconds = time.perf_counter() - t
    for c in copies:
        m = c.data
        bpy.data.objects.remove(c)
        bpy.data.meshes.remove(m)
    for o in objects:
        o.hide_render = False
    return seconds


def interpolate_time(points, error):
    """Time at which a (time, error) curve reaches ``error`` (log-log interpolation)."""
    pts = sorted(points)
    for (t0, e0), (t1, e1) in zip(pts, pts[1:]):
        if (e0 - error) * (e1 - error) <= 0 and e0 != e1:
            f = (np.log(error) - np.log(e0)) / (np.log(e1) - np.log(e0))
            return float(np.exp(np.log(t0) + f * (np.log(t1) - np.log(t0))))
    return None


def reference(objects, spp, cache=None):
    """The Cycles reference of the Cornell box ``objects``: (corner radiance of seed 11, of seed
    12, seconds), from the .npz ``cache`` when it exists (and stored there when given)."""
    if cache and os.path.exists(cache):
        data = np.load(cache)
        return data["a"], data["b"], float(data["seconds"])
    print(f"reference: Cycles {spp} spp × 2 seeds ...", flush=True)
    t = time.perf_counter()
    ref_a = stack(cycles_oracle.bake_corner_radiance(objects, spp, seed=11), objects)
    ref_b = stack(cycles_oracle.bake_corner_radiance(objects, spp, seed=12), objects)
    seconds = time.perf_counter() - t
    if cache:
        np.savez(cache, a=ref_a, b=ref_b, seconds=seconds)
    return ref_a, ref_b, seconds


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ref-spp", type=int, default=512)
    ap.add_argument("--spp", type=int, nargs="+", default=[4, 16, 64, 256])
    ap.add_argument("--out", help="also write the table as Markdown to this file")
    ap.add_argument("--ref-cache", help="reuse (or store) the reference bake in this .npz")
    args = ap.parse_args(argv)

    radiosity_baker.register()
    ref_a, ref_b, ref_seconds = reference(scene(), args.ref_spp, args.ref_cache)
    ref = 0.5 * (ref_a + ref_b)
    ref_noise = relative_rmse(ref_a, ref_b) / 2.0
    rows = []
    ours = []
    for name, kw in SETTINGS.items():
        objects = scene()
        t = time.perf_counter()
        report = radiosity_baker.bake(**kw)
        seconds = time.perf_counter() - t
        ours_v = stack({o.name: corner_radiance(o) for o in objects}, objects)
        err = relative_rmse(ours_v, ref)
        ours.append((seconds, err))
        rows.append((f"radiosity {name}", seconds, err,
                     f"{report.elements // 2} elements, {report.shots} shots, "
                     f"{report.rays / 1e6:.1f} M rays, {report.rays_per_second / 1e6:.2f} M rays/s"))
    cyc = []
    cyc_err_64 = None
    for spp in args.spp:
        objects = scene()
        t = time.perf_counter()
        values = stack(cycles_oracle.bake_corner_radiance(objects, spp, seed=1), objects)
        seconds = time.perf_counter() - t
        err = relative_rmse(values, ref)
        vc = cycles_vertex_bake_seconds(objects, spp * len(cycles_oracle._INSIDE))
        cyc.append((seconds, err))
        if spp == 64:
            cyc_err_64 = err
        rows.append((f"cycles {spp} spp/texel", seconds, err,
                     f"own colour-attribute bake at {spp * len(cycles_oracle._INSIDE)} spp: {vc:.2f} s"))

    lines = ["| run | seconds | luminance rel. RMSE | notes |", "|---|---:|---:|---|"]
    for name, s, e, note in rows:
        lines.append(f"| {name} | {s:.2f} | {e:.4f} | {note} |")
    lines.append("")
    lines.append(f"Reference: Cycles {args.ref_spp} spp/texel × 2 seeds ({ref_seconds:.0f} s), "
                 f"its own noise {ref_noise:.4f}.")
    if cyc_err_64 is not None:
        t_ours = interpolate_time(ours, cyc_err_64)
        t_cyc = dict(zip(args.spp, [c[0] for c in cyc])).get(64)
        lines.append(f"Cycles at 64 spp reaches error {cyc_err_64:.4f} in {t_cyc:.2f} s; "
                     + (f"our bake reaches it in {t_ours:.2f} s." if t_ours else
                        "our curve does not cross that error within the settings run."))
    text = "\n".join(lines)
    print(text)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write("# Cornell box: radiosity vs Cycles\n\nMade by `bench/cornell_vs_cycles.py` "
                     f"on {os.cpu_count()} cores.\n\n" + text + "\n")


if __name__ == "__main__":
    main()
