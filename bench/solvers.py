"""Benchmark: overshooting and the three solvers — shots, sweeps, time and error to a given
unshot fraction on bright interiors.

Run: ``.venv/bin/python -m bench.solvers [--out docs/bench_solvers.md]``

Scenes (``core.demo_scenes``): ``bright_room(ρ)`` — the shadow room (two blocks, a small lamp)
with every surface of reflectance ρ — and the white furnace box of uniform Le and ρ. For each,
progressive refinement with and without overshooting is run once to the smallest unshot
fraction; the shots at which it first crosses each fraction are read off its progress reports.
Gauss-Seidel runs to each fraction separately. Error: luminance relative RMSE over every face
corner against a Gauss-Seidel solve to 1e-5 unshot of the same scene (same form factors), so it
is the solver's error alone. Every figure comes from this run on this machine.
"""
import argparse
import re
import time

import numpy as np

from radiosity_baker.core import demo_scenes as ds
from radiosity_baker.core.pipeline import bake_scene
from radiosity_baker.core.settings import BakeSettings
from radiosity_baker.core.solver import LUMINANCE

FRACTIONS = [0.1, 0.03, 0.01, 0.003]
_SHOT = re.compile(r"shot (\d+) patches, unshot ([0-9.]+)%")


def scenes():
    yield "bright room ρ 0.7", ds.to_scene(*ds.bright_room(0.7, 3))
    yield "bright room ρ 0.9", ds.to_scene(*ds.bright_room(0.9, 3))
    yield "bright room ρ 0.95", ds.to_scene(*ds.bright_room(0.95, 3))
    yield "furnace ρ 0.99", ds.to_scene(ds.closed_box(resolution=4), {"Box": ((0.99,) * 3, (1.0,) * 3)})


def rmse(a, b, mask):
    la, lb = a[mask] @ LUMINANCE, b[mask] @ LUMINANCE
    return float(np.sqrt(np.mean((la - lb) ** 2)) / np.mean(lb))


def shots_to(trace, fraction):
    """First shot count at which the unshot fraction was ≤ ``fraction`` (None: never)."""
    for shots, unshot in trace:
        if unshot <= fraction * 100:
            return shots
    return None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="also write the tables as Markdown here")
    ap.add_argument("--max-shots", type=int, default=60000)
    args = ap.parse_args(argv)
    lines = ["# Solvers: overshooting, Gauss-Seidel, Jacobi", "",
             "From `.venv/bin/python -m bench.solvers` (2 cores). Shots to reach each unshot "
             "fraction, progressive refinement without and with overshooting; error = luminance "
             "RMSE against the converged solve, at the smallest fraction.", ""]
    for name, scene in scenes():
        ref = bake_scene(scene, BakeSettings(solver="GAUSS_SEIDEL", unshot_threshold=1e-5,
                                             matrix_budget_mb=4096))
        mask = ref.scene.geometry.faces >= 0
        patches = ref.hierarchy.n_patches
        lines += [f"## {name} ({patches} patches incl. back sides, {ref.hierarchy.n_receivers} "
                  "receivers)", "",
                  "| solver | " + " | ".join(f"to {f:.1%}" for f in FRACTIONS) +
                  f" | time to {FRACTIONS[-1]:.1%} | error |", "|---" * (len(FRACTIONS) + 3) + "|"]
        rows = {}
        for label, ov in (("progressive", False), ("progressive + overshoot", True)):
            trace = []

            def progress(f, m):
                hit = _SHOT.search(m)
                if hit:
                    trace.append((int(hit.group(1)), float(hit.group(2))))

            t = time.perf_counter()
            r = bake_scene(scene, BakeSettings(solver="PROGRESSIVE", overshoot=ov,
                                               unshot_threshold=FRACTIONS[-1],
                                               max_shots=args.max_shots, max_seconds=1800),
                           progress=progress)
            sec = time.perf_counter() - t
            got = [shots_to(trace, f) for f in FRACTIONS]
            rows[label] = got
            err = rmse(r.corner_radiance, ref.corner_radiance, mask)
            cells = [str(g) if g is not None else f"> {r.report.shots}" for g in got]
            lines.append(f"| {label} (shots) | " + " | ".join(cells) + f" | {sec:.1f} s | {err:.2%} |")
        for label, solver in (("Gauss-Seidel", "GAUSS_SEIDEL"), ("Jacobi", "JACOBI")):
            sweeps, sec, err = [], 0.0, 0.0
            for f in FRACTIONS:
                t = time.perf_counter()
                r = bake_scene(scene, BakeSettings(solver=solver, unshot_threshold=f,
                                                   matrix_budget_mb=4096))
                sec = time.perf_counter() - t
                sweeps.append(str(r.report.iterations))
                err = rmse(r.corner_radiance, ref.corner_radiance, mask)
            lines.append(f"| {label} (sweeps) | " + " | ".join(sweeps) + f" | {sec:.1f} s | {err:.2%} |")
        a, b = rows["progressive"], rows["progressive + overshoot"]
        ratios = [f"{x / y:.1f}×" if x and y else "—" for x, y in zip(a, b)]
        lines += ["", "Overshooting cuts the shots by " + ", ".join(
            f"{r} (to {f:.1%})" for r, f in zip(ratios, FRACTIONS)) + ".", ""]
        print("\n".join(lines[-(len(FRACTIONS) + 6):]), flush=True)
    text = "\n".join(lines) + "\n"
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text)


if __name__ == "__main__":
    main()
