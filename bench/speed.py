"""Benchmark: run time against error, our bake vs Cycles, on five scenes; relight; rays/s.

Run: ``.venv/bin/python -m bench.speed [--scenes cornell office boxes furnace floorplan]
[--spp 4 16 64 256 1024] [--ref-spp N] [--out docs/bench_speed.md]``

Every time below is measured in this run on this machine; only the references are cached
(``bench/.cache``, made on first use; they are the judge, not a contestant).

- **Error**: luminance relative RMSE over every face corner against a high-sample Cycles
  reference (the mean of two seeds, :mod:`tests.cycles_oracle`: an image bake at the corners,
  because Cycles' own colour-attribute bake lands values on the wrong corners in Blender 5.x).
  The reference's own noise σ is estimated from its two seeds and printed; the *corrected* error
  is √(error² − σ²) (independent noise adds in quadrature), so that an error near σ is not
  mistaken for the reference's noise. The furnace box has an exact answer instead (L = 2).
- **Its uncertainty**: the corrected error² is the mean over corners of (ours − seed A)·(ours −
  seed B) (the seeds' noises are independent: at 16 spp/texel their errors correlate 0.03), so
  its standard error is that product's spread over √corners; the tables give the 90 % range
  beside each corrected error. At 512 spp/texel (σ = 4.0 %) the office at 64 samples read
  1.53 %, range 1.10–1.83 %; its reference now has 2048 spp/texel (:data:`REF_SPP`, σ = 2.0 %):
  0.89 %, range 0.72–1.04 %.
- **Cycles' time**: Cycles' own COMBINED bake to colour attributes (CPU, triangulated copies)
  at the same samples per corner as the oracle point it is paired with (10 × the oracle's samples
  per texel: the oracle averages 10 texels per corner). Its values are not used.
- **Our time**: ``radiosity_baker.bake()`` from the Blender scene to written colour attributes
  (export, hierarchy, solve, write).
- **Repeats**: a run shorter than 20 s — ours or Cycles' — is timed up to three times and the
  fastest kept (the values are the same each time: the seeds are fixed); this shared machine's
  speed drifts by up to a third between minutes, and short runs feel it most (Cycles' 2560 spp
  Cornell bake, the point the 1 % figure leans on, took 10.8 s in one run and 15.5 s in
  another when it was timed once).
- **Peak memory**: the process's resident memory above what it held before the run (sampled
  every 5 ms). Cycles reuses the memory its earlier bakes in the process allocated, so its
  figures after the first read near 0; ours are what a bake adds to a Blender session.
- **Speed-up at equal error**: each curve's time at the error (log-log interpolation between
  its points), Cycles' over ours, at 2 % and 1 % corrected error. Ours is the ray-gather
  sweep's time there or the fastest of our runs already at or under the error (a sweep point,
  or the cheaper bake with 8 shadow rays per light instead of 16), whichever is less.
"""
import argparse
import hashlib
import os
import sys
import threading
import time
from typing import NamedTuple

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))

import bpy  # noqa: E402

import radiosity_baker  # noqa: E402
from radiosity_baker.core import demo_scenes as ds  # noqa: E402
from radiosity_baker.operators import demo  # noqa: E402
import cycles_oracle  # noqa: E402
from conftest import corner_radiance, luminance, relative_rmse  # noqa: E402

from bench.cornell_vs_cycles import cycles_vertex_bake_seconds  # noqa: E402
from bench.plot import loglog_panels  # noqa: E402

CACHE = os.path.join(HERE, ".cache")


def _oracle_key():
    """8 hex digits of the oracle's source: a cached reference baked by another oracle (another
    probe, another sampling) is not this one's, and is baked again rather than trusted."""
    with open(cycles_oracle.__file__, "rb") as f:
        return hashlib.sha1(f.read()).hexdigest()[:8]

#: Our settings on the curve: (label, keyword arguments of radiosity_baker.bake). Every run
#: shows each face's normal side (``side_output="FRONT"``), as Cycles' bake does (the default
#: *Auto* showed the inside of the office's lamp shade, lit at point-blank range, until it
#: looked at the scene's light too; it now shows the outside, and the figures are the same).
_FRONT = dict(side_output="FRONT")
#: The ray-gather sweep comes first (:data:`SWEEP` points): its curve is interpolated.
OURS = [
    ("ray gather, 4 samples", dict(solver="RAY_GATHER", visibility_samples=4, **_FRONT)),
    ("ray gather, 8 samples", dict(solver="RAY_GATHER", visibility_samples=8, **_FRONT)),
    ("ray gather, 16 samples", dict(solver="RAY_GATHER", **_FRONT)),
    ("ray gather, 32 samples", dict(solver="RAY_GATHER", visibility_samples=32, **_FRONT)),
    ("ray gather, 64 samples", dict(solver="RAY_GATHER", visibility_samples=64, **_FRONT)),
    ("progressive", dict(solver="PROGRESSIVE", **_FRONT)),
    ("default solver (AUTO)", dict(**_FRONT)),
    # Cheaper still: half the default shadow rays to each light (the Cornell box's light needs
    # no more: 1.37 % at 8 light samples and at 16; the office's lamp does: 2.51 against 2.36 %).
    ("ray gather, 4 samples, 8 light samples",
     dict(solver="RAY_GATHER", visibility_samples=4, light_samples=8, **_FRONT)),
]
SWEEP = 5


# -- scenes ------------------------------------------------------------------------------------

def _fresh():
    bpy.ops.wm.read_factory_settings(use_empty=True)   # the add-on stays registered
    scene = bpy.context.scene
    demo.black_world(scene)
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    return scene


def cornell():
    return demo.cornell_scene(resolution=8)


def office():
    _fresh()
    return demo.office_objects()[0]


def boxes():
    _fresh()
    return demo.build_specs(*ds.shadow_room(6, 6))


def furnace():
    _fresh()
    return demo.build_specs(*ds.furnace_box(6))


def floorplan():
    _fresh()
    return demo.build_specs(*ds.floor_plan())


SCENES = {"cornell": cornell, "office": office, "boxes": boxes, "furnace": furnace,
          "floorplan": floorplan}
#: Highest oracle samples per texel per scene (the office's and boxes' oracle bakes take
#: minutes at 1024; past the last point Cycles' curve is extrapolated as error ∝ 1/√time).
SPP_LIMIT = {"office": 256, "boxes": 256, "furnace": 256}
#: Objects left out of the error: emitters (Cycles bakes a light's own face as its emission).
EMITTERS = {"Light", "Lamp", "Luminaire0", "Luminaire1"}


def measured(objects):
    return [o for o in objects if o.name not in EMITTERS]


def stack(values, objects):
    return np.concatenate([values[o.name] for o in measured(objects)])


# -- measuring ---------------------------------------------------------------------------------

class PeakMemory:
    """Peak resident memory (MB) above the start, sampled on a thread while the block runs."""

    def __enter__(self):
        self.base = self.peak = _rss_mb()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def _sample(self):
        while not self._stop.wait(0.005):
            self.peak = max(self.peak, _rss_mb())

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, _rss_mb())
        self.mb = self.peak - self.base


def _rss_mb():
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return 0.0


class Reference(NamedTuple):
    """A scene's Cycles reference: two seeds' corner radiance, (n, 3) each, in
    :func:`measured` order."""
    a: np.ndarray
    b: np.ndarray

    @property
    def mean(self):
        return 0.5 * (self.a + self.b)

    @property
    def noise(self):
        """The mean's noise σ (relative RMSE): half the seeds' difference."""
        return relative_rmse(self.a, self.b) / 2.0


#: Cycles samples per texel of each scene's reference (others: ``--ref-spp``). The office's
#: light is mostly indirect and from a lamp shade's bright inside: at 512 its noise σ was 4 %.
REF_SPP = {"office": 2048}


def ref_spp(name, given=None):
    """The reference samples per texel of scene ``name``: ``given``, else :data:`REF_SPP`'s,
    else 512."""
    return given if given else REF_SPP.get(name, 512)


def reference(name, make, spp):
    """Scene ``name``'s :class:`Reference` at ``spp`` samples per texel, cached in bench/.cache
    under the oracle's key (:func:`_oracle_key`)."""
    os.makedirs(CACHE, exist_ok=True)
    path = os.path.join(CACHE, f"{name}_ref{spp}_{_oracle_key()}.npz")
    if not os.path.exists(path):
        print(f"{name}: reference, Cycles {spp} spp/texel × 2 seeds (cached in {path}) ...",
              flush=True)
        objects = make()
        a = stack(cycles_oracle.bake_corner_radiance(measured(objects), spp, seed=11), objects)
        b = stack(cycles_oracle.bake_corner_radiance(measured(objects), spp, seed=12), objects)
        np.savez(path, a=a, b=b)
    data = np.load(path)
    return Reference(data["a"], data["b"])


def corrected(err, noise):
    return float(np.sqrt(max(err * err - noise * noise, 0.0)))


def corrected_range(values, ref, z=1.645):
    """The 90 % range (lo, hi) of the corrected error of ``values`` (n, 3) against ``ref``
    (a :class:`Reference`; None: (None, None)): its square is the mean over corners of
    (ours − A)(ours − B) / mean², whose standard error is their spread / √n."""
    if ref is None:
        return None, None
    x, a, b = luminance(values), luminance(ref.a), luminance(ref.b)
    t = (x - a) * (x - b) / np.mean(0.5 * (a + b)) ** 2
    se = z * t.std() / np.sqrt(len(t))
    return (float(np.sqrt(max(t.mean() - se, 0.0))), float(np.sqrt(max(t.mean() + se, 0.0))))


def _range(lo_hi):
    lo, hi = lo_hi
    return "" if lo is None else f" ({lo:.2%}–{hi:.2%})"


def time_at(points, error):
    """A (seconds, error) curve's time at ``error``: log-log interpolation between the two
    neighbouring points (sorted by time) whose errors straddle it; None if none do."""
    pts = sorted(points)
    for (t0, e0), (t1, e1) in zip(pts, pts[1:]):
        if e0 > 0 and e1 > 0 and (e0 - error) * (e1 - error) <= 0 and e0 != e1:
            f = (np.log(error) - np.log(e0)) / (np.log(e1) - np.log(e0))
            return float(np.exp(np.log(t0) + f * (np.log(t1) - np.log(t0))))
    return None


#: Runs shorter than this many seconds — ours and Cycles' alike — are timed up to
#: :data:`REPEATS` times and the fastest kept (this shared 2-core machine's speed drifts by a
#: third between minutes; a run's values are the same each time: the seeds are fixed).
REPEAT_UNDER_S = 20.0
REPEATS = 3


def best_of(run):
    """``run()`` → (seconds, …) repeated while shorter than :data:`REPEAT_UNDER_S`, up to
    :data:`REPEATS` times: the fastest run's seconds with the first run's other results."""
    first = run()
    seconds = first[0]
    for _ in range(REPEATS - 1):
        if seconds >= REPEAT_UNDER_S:
            break
        seconds = min(seconds, run()[0])
    return (seconds,) + tuple(first[1:])


def run_ours(make, kw, ref, noise, seeds=None):
    """(seconds, error, corrected, peak MB, report, corrected's 90 % range) of our bake;
    ``seeds``: the :class:`Reference` behind ``ref``, for the range."""
    def once():
        objects = make()
        radiosity_baker.clear()            # a repeat is a bake, not a relight of the last
        with PeakMemory() as mem:
            t = time.perf_counter()
            report = radiosity_baker.bake(**kw)
            seconds = time.perf_counter() - t
        assert not report.relit
        values = (None if ref is None else
                  stack({o.name: corner_radiance(o) for o in measured(objects)}, objects))
        return seconds, mem.mb, report, values

    seconds, mb, report, values = best_of(once)
    if ref is None:
        return seconds, None, None, mb, report, (None, None)
    err = relative_rmse(values, ref)
    return seconds, err, corrected(err, noise), mb, report, corrected_range(values, seeds)


def run_cycles(make, spp, ref, noise, seeds=None):
    """(vertex-bake seconds, its peak MB, oracle error, corrected, oracle seconds, corrected's
    90 % range)."""
    objects = make()
    t = time.perf_counter()
    values = stack(cycles_oracle.bake_corner_radiance(measured(objects), spp, seed=1), objects)
    oracle_s = time.perf_counter() - t
    err = relative_rmse(values, ref) if ref is not None else None
    def once():
        objects = make()
        with PeakMemory() as mem:
            seconds = cycles_vertex_bake_seconds(measured(objects),
                                                 spp * len(cycles_oracle._INSIDE))
        return seconds, mem.mb

    seconds, mb = best_of(once)
    return (seconds, mb, err, corrected(err, noise) if err is not None else None, oracle_s,
            corrected_range(values, seeds) if err is not None else (None, None))


# -- the scenes' runs --------------------------------------------------------------------------

def bench_scene(name, spp_list, ref_spp, lines, panels, speedups):
    make = SCENES[name]
    if name == "furnace":
        objects = make()
        n = sum(len(o.data.loops) for o in measured(objects))
        ref, noise, seeds = np.full((n, 3), 2.0), 0.0, None
    else:
        seeds = reference(name, make, ref_spp)
        ref, noise = seeds.mean, seeds.noise
    lines += [f"### {name}", "", "| run | seconds | peak MB | error | corrected (90 % range) "
              "| notes |", "|---|---:|---:|---:|---:|---|"]
    ours, cyc = [], []
    for label, kw in OURS:
        s, e, c, mb, rep, band = run_ours(make, kw, ref, noise, seeds)
        ours.append((s, c))
        lines.append(f"| {label} | {s:.2f} | {mb:.0f} | {e:.2%} | {c:.2%}{_range(band)} | "
                     f"{rep.solver}, "
                     f"{rep.elements // 2} elements, {rep.rays / 1e6:.1f} M rays, "
                     f"{rep.rays_per_second / 1e6:.2f} M rays/s |")
        print(lines[-1], flush=True)
    for spp in spp_list:
        s, mb, e, c, oracle_s, band = run_cycles(make, spp, ref, noise, seeds)
        cyc.append((s, c))
        lines.append(f"| Cycles {spp * len(cycles_oracle._INSIDE)} spp | {s:.2f} | {mb:.0f} | "
                     f"{e:.2%} | {c:.2%}{_range(band)} | error from the oracle at {spp} spp/texel "
                     f"({oracle_s:.1f} s) |")
        print(lines[-1], flush=True)
    ref_note = ("exact answer L = 2" if name == "furnace" else
                f"Cycles {ref_spp} spp/texel × 2 seeds, its noise σ = {noise:.2%}")
    lines += ["", f"Reference: {ref_note}.", ""]
    for goal in (0.02, 0.01):
        t_c, how = cycles_time_at(cyc, goal)
        t_o = ours_time_at(ours, goal)
        speedups.append((name, goal, t_o, t_c, how))
        lines.append(f"- at {goal:.0%} corrected error: ours "
                     + (f"{t_o:.2f} s" if t_o else "not reached") + ", Cycles "
                     + (f"{t_c:.2f} s{how}" if t_c else "not reached")
                     + (f" → **{t_c / t_o:.1f}×**" if t_o and t_c else ""))
    lines.append("")
    panels.append((name.upper(), {"OURS (RAY GATHER)": [p for p in ours[:SWEEP] if p[1]],
                                  "OURS (PROGRESSIVE)": [p for p in ours[SWEEP:SWEEP + 1]
                                                         if p[1]],
                                  "OURS (8 LIGHT SAMPLES)": [p for p in ours[SWEEP + 2:]
                                                             if p[1]],
                                  "CYCLES": [p for p in cyc if p[1]]}))


def ours_time_at(ours, goal):
    """Our time at ``goal``: along the ray-gather sweep (its first :data:`SWEEP` points), or
    the time of the fastest run whose error is already at or under the goal, whichever is
    less."""
    times = [time_at(ours[:SWEEP], goal)] + [s for s, c in ours if c is not None and c <= goal]
    times = [t for t in times if t]
    return min(times) if times else None


def cycles_time_at(cyc, goal):
    """Cycles' time at ``goal`` along its curve, or — below its last point — extrapolated from
    that point with Monte Carlo's error ∝ 1/√time: (seconds, note)."""
    t = time_at(cyc, goal)
    if t is not None:
        return t, ""
    pts = [(s, c) for s, c in sorted(cyc) if c]
    if pts and pts[-1][1] > goal:
        s, c = pts[-1]
        return s * (c / goal) ** 2, " (extrapolated: error ∝ 1/√time)"
    return None, ""


def bench_floorplan(lines, cycles_spp=4):
    objects = floorplan()
    tris = sum(len(o.data.polygons) for o in objects)
    lines += ["### floor plan", "", f"20 rooms, {tris} triangles, {len(objects)} objects.", "",
              "| run | seconds | peak MB | notes |", "|---|---:|---:|---|"]
    for label, kw in [("default (AUTO)", dict())]:
        s, _, _, mb, rep, _ = run_ours(floorplan, kw, None, 0.0)
        lines.append(f"| {label} | {s:.1f} | {mb:.0f} | {rep.summary()}; stages "
                     + ", ".join(f"{k} {v:.1f} s" for k, v in rep.seconds.items() if v >= 0.05)
                     + " |")
        print(lines[-1], flush=True)
    objects = floorplan()
    with PeakMemory() as mem:
        s = cycles_vertex_bake_seconds(measured(objects), cycles_spp * len(cycles_oracle._INSIDE))
    lines.append(f"| Cycles {cycles_spp * len(cycles_oracle._INSIDE)} spp (time only) | {s:.1f} | "
                 f"{mem.mb:.0f} | no reference at this size |")
    print(lines[-1], flush=True)
    lines.append("")


def bench_relight(lines):
    """The office baked, then its wall colour and lamp strength changed and baked again."""
    lines += ["### relight (office)", "", "| solver | bake s | relight s | rays in the relight |",
              "|---|---:|---:|---:|"]
    for solver in ("RAY_GATHER", "PROGRESSIVE"):
        office()
        t = time.perf_counter()
        radiosity_baker.bake(solver=solver)
        first = time.perf_counter() - t
        node = bpy.data.materials["Wall"].node_tree.nodes["Diffuse BSDF"]
        node.inputs["Color"].default_value = (0.3, 0.55, 0.35, 1.0)
        bpy.data.lights["Lamp"].energy = 90.0
        t = time.perf_counter()
        rep = radiosity_baker.bake(solver=solver)
        relight = time.perf_counter() - t
        assert rep.relit
        lines.append(f"| {solver} | {first:.2f} | {relight:.2f} | {rep.rays} |")
        print(lines[-1], flush=True)
    lines.append("")


def bench_rays(lines):
    from bench.rays import raw_throughput
    raw1, raw_all, _ = raw_throughput()
    cornell()
    rep = radiosity_baker.bake(solver="PROGRESSIVE")
    cornell()
    rg = radiosity_baker.bake(solver="RAY_GATHER")
    lines += ["### rays per second", "",
              f"- raw embreex occlusion: {raw1 / 1e6:.2f} M rays/s on 1 thread, "
              f"{raw_all / 1e6:.2f} M rays/s on {os.cpu_count()} threads (RayCaster)",
              f"- sustained during a Cornell box bake (rays / time in direct light and form "
              f"factors, numpy work included): progressive {rep.rays_per_second / 1e6:.2f} M rays/s, "
              f"ray gather {rg.rays_per_second / 1e6:.2f} M rays/s", ""]
    print("\n".join(lines[-4:]), flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", nargs="+", default=list(SCENES))
    ap.add_argument("--spp", type=int, nargs="+", default=[4, 16, 64, 256, 1024],
                    help="Cycles samples per texel of the oracle (× 10 per corner)")
    ap.add_argument("--ref-spp", type=int, default=None,
                    help="the references' samples per texel (default: REF_SPP, else 512)")
    ap.add_argument("--out", help="write the tables as Markdown here (and the plot beside it)")
    ap.add_argument("--no-relight", action="store_true")
    ap.add_argument("--no-rays", action="store_true")
    ap.add_argument("--refs-only", action="store_true", help="only make the cached references")
    args = ap.parse_args(argv)
    radiosity_baker.register()
    if args.refs_only:
        for name in args.scenes:
            if name not in ("furnace", "floorplan"):
                reference(name, SCENES[name], ref_spp(name, args.ref_spp))
        return
    lines, panels, speedups = [], [], []
    for name in args.scenes:
        if name == "floorplan":
            bench_floorplan(lines)
        else:
            spp = [x for x in args.spp if x <= SPP_LIMIT.get(name, x)]
            bench_scene(name, spp, ref_spp(name, args.ref_spp), lines, panels, speedups)
    if not args.no_relight:
        bench_relight(lines)
    if not args.no_rays:
        bench_rays(lines)
    summary = ["| scene | goal (corrected error) | ours s | Cycles s | speed-up |",
               "|---|---:|---:|---:|---:|"]
    for name, goal, t_o, t_c, how in speedups:
        summary.append(f"| {name} | {goal:.0%} | " + (f"{t_o:.2f}" if t_o else "not reached")
                       + " | " + (f"{t_c:.2f}{'*' if how else ''}" if t_c else "–") + " | "
                       + (f"{t_c / t_o:.1f}×" if t_o and t_c else "–") + " |")
    summary.append("")
    summary.append("\\* extrapolated past Cycles' last point with error ∝ 1/√time.")
    text = "\n".join(["## Speed-up at equal error", ""] + summary + [""] + lines)
    print(text)
    if args.out:
        png = os.path.splitext(args.out)[0] + ".png"
        if panels:
            loglog_panels(png, panels, "SECONDS", "CORRECTED ERROR")
        with open(args.out, "w") as fh:
            fh.write("# Speed: run time against error\n\nMade by `.venv/bin/python -m bench.speed` "
                     f"on {os.cpu_count()} cores; see the module's docstring for how each figure "
                     "is measured.\n\n" + (f"![error against time]({os.path.basename(png)})\n\n"
                                           if panels else "") + text + "\n")


if __name__ == "__main__":
    main()
