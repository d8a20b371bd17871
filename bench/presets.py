"""Benchmark: the four quality presets on the Cornell box — time and error against Cycles.

Run: ``.venv/bin/python -m bench.presets [--ref-cache ref.npz] [--out docs/bench_presets.md]``

Error = luminance relative RMSE over every face corner against a Cycles reference (512 spp per
texel × 2 seeds, as ``bench.cornell_vs_cycles``; its own noise is printed). Every figure comes
from this run on this machine; the element size is the scene's automatic one in every preset.
"""
import argparse
import os
import time


from bench.cornell_vs_cycles import reference, scene, stack

import radiosity_baker
from radiosity_baker.core.settings import PRESETS
from conftest import corner_radiance, relative_rmse


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ref-spp", type=int, default=512)
    ap.add_argument("--ref-cache", help="reuse (or store) the reference bake in this .npz")
    ap.add_argument("--out", help="also write the table as Markdown to this file")
    args = ap.parse_args(argv)
    radiosity_baker.register()
    ref_a, ref_b, _ = reference(scene(), args.ref_spp, args.ref_cache)
    ref = 0.5 * (ref_a + ref_b)
    lines = ["| preset | seconds | luminance rel. RMSE | elements | shots or sweeps | unshot |",
             "|---|---:|---:|---:|---:|---:|"]
    for name, (label, _, _) in PRESETS.items():
        objects = scene()
        t = time.perf_counter()
        rep = radiosity_baker.bake(preset=name)
        seconds = time.perf_counter() - t
        err = relative_rmse(stack({o.name: corner_radiance(o) for o in objects}, objects), ref)
        steps = (f"{rep.shots} shots" if rep.solver == "PROGRESSIVE"
                 else f"{rep.iterations} sweeps")
        lines.append(f"| {label} | {seconds:.2f} | {err:.2%} | {rep.elements // 2} | {steps} | "
                     f"{rep.unshot_fraction:.2%} |")
        print(lines[-1], flush=True)
    lines.append("")
    lines.append(f"Reference noise: {relative_rmse(ref_a, ref_b) / 2:.2%}. {os.cpu_count()} cores.")
    text = "\n".join(lines)
    print(text)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write("# Quality presets on the Cornell box\n\nMade by `.venv/bin/python -m "
                     "bench.presets`.\n\n" + text + "\n")


if __name__ == "__main__":
    main()
