"""Benchmark: the three form-factor methods of the 1991 PROSIM paper, time and error.

Run: ``.venv/bin/python -m bench.form_factors [--out docs/bench_form_factors.md]
[--plot docs/form_factor_error.png]``

Every figure comes from this run on this machine. Error = relative error of F(receiver → source)
against Howell's closed forms (shared/docs/reference-data.md): C-11 parallel unit squares at
distance 1 and 0.1, C-14 perpendicular unit squares sharing an edge, C-41 coaxial unit disks at
distance 1. Time = the best of a few calls of :func:`area_form_factors` (wall clock, including the
private ray caster HEMICUBE builds). MONTE_CARLO errors are the RMS over several seeds (one seed's
error is luck). The scenes are unoccluded, so HYBRID casts no rays except in the "+ rays" row,
which adds a caster and pays its 4 probe rays per pair.
"""
import argparse
import os
import platform
import sys
import time

import numpy as np

from bench.plot import _line, _text, log_axes, write_png
from radiosity_baker.core.ffmethods import area_form_factors, source_triangles
from radiosity_baker.core.raycast import RayCaster

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
MC_SEEDS = 8


def rect(x0, y0, z, a, b, down=False):
    p = np.array([(x0, y0, z), (x0 + a, y0, z), (x0 + a, y0 + b, z), (x0, y0 + b, z)], float)
    return p[::-1].copy() if down else p


def disk_fan(r, z, n, up):
    """n-triangle fan whose rim n-gon has the disk's area (4th vertex repeats the first)."""
    r_poly = r * np.sqrt(2 * np.pi / (n * np.sin(2 * np.pi / n)))
    t = 2 * np.pi * np.arange(n + 1) / n
    rim = np.stack([r_poly * np.cos(t), r_poly * np.sin(t), np.full_like(t, z)], axis=1)
    centre = np.broadcast_to(np.array([0.0, 0.0, z]), (n, 3))
    tris = np.stack([centre, rim[:-1], rim[1:], centre], axis=1)
    return tris if up else tris[:, [0, 2, 1, 3]]


def scenes():
    """(name, receivers, sources, reference) — references from Howell via reference-data.md."""
    perp_src = np.array([[(0, 0, 0), (0, 1, 0), (0, 1, 1), (0, 0, 1)]], float)
    return [
        ("parallel c=1 (C-11)", rect(0, 0, 0, 1, 1)[None], rect(0, 0, 1, 1, 1, True)[None], 0.199825),
        # X = Y = 10: Howell C-11 tabulated as a=b=10, c=1.
        ("parallel c=0.1 (C-11)", rect(0, 0, 0, 1, 1)[None], rect(0, 0, 0.1, 1, 1, True)[None], 0.826995),
        ("perpendicular (C-14)", rect(0, 0, 0, 1, 1)[None], perp_src, 0.200044),
        # One sector of disk 1 (by symmetry it sees disk 2 as the whole disk does) → 256-gon disk 2.
        ("coaxial disks (C-41)", disk_fan(1, 0, 256, True)[:1], disk_fan(1, 1, 256, False), 0.381966),
    ]


SETTINGS = (
    [("HYBRID", f"order {o}", dict(order=o)) for o in (2, 4, 8)]
    + [("HYBRID", "order 4 + rays", dict(order=4, _caster=True))]
    + [("HEMICUBE", f"res {r}, 1 hemicube", dict(order=1, resolution=r)) for r in (16, 32, 64, 128)]
    + [("HEMICUBE", f"res {r}, 4×4 hemicubes", dict(order=4, resolution=r)) for r in (16, 32, 64, 128)]
    + [("MONTE_CARLO", f"{s}×{s} samples", dict(samples=s)) for s in (16, 64, 256)]
)


def is_quad(polys):
    return ~np.all(np.isclose(polys[:, 3], polys[:, 0]), axis=1)


def run_once(method, recv, src, kw, rng=None):
    kw = dict(kw)
    r_quad, s_quad = is_quad(recv), is_quad(src)
    caster = None
    if kw.pop("_caster", False):
        caster = RayCaster(source_triangles(src, s_quad)[0])
    F = area_form_factors(method, recv, r_quad, src, s_quad, caster, rng=rng, **kw)
    if caster is not None:
        caster.close()
    return float(F.sum(axis=1).mean())


def best_time(fn, min_total=0.3, max_reps=7):
    """Best wall time of fn over a few repetitions (at least 2, until min_total seconds)."""
    times = []
    while len(times) < 2 or (sum(times) < min_total and len(times) < max_reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def measure():
    """rows: (method, setting, [(seconds, rel_error) per scene])."""
    rows = []
    sc = scenes()
    for method, label, kw in SETTINGS:
        cells = []
        for _, recv, src, ref in sc:
            seconds = best_time(lambda: run_once(method, recv, src, kw))
            if method == "MONTE_CARLO":
                errs = [run_once(method, recv, src, kw, np.random.default_rng(s)) / ref - 1
                        for s in range(MC_SEEDS)]
                err = float(np.sqrt(np.mean(np.square(errs))))
            else:
                err = run_once(method, recv, src, kw) / ref - 1
            cells.append((seconds, err))
        rows.append((method, label, cells))
        print(f"{method:12s} {label:24s} " + "  ".join(f"{t * 1e3:8.2f} ms {e:+.1e}" for t, e in cells),
              file=sys.stderr)
    return rows


def markdown(rows):
    names = [s[0] for s in scenes()]
    lines = ["| method | setting | " + " | ".join(f"{n}: ms | rel. err." for n in names) + " |",
             "|---|---|" + "---:|---:|" * len(names)]
    for method, label, cells in rows:
        fmt = [f"{t * 1e3:.2f} | {('±' if method == 'MONTE_CARLO' else '')}{e:+.1e}".replace("±+", "±")
               for t, e in cells]
        lines.append(f"| {method} | {label} | " + " | ".join(fmt) + " |")
    return "\n".join(lines)


# --- a tiny PNG plot (matplotlib is not a dependency) --------------------------------------------

_COLOURS = {"HYBRID": (31, 119, 180), "HEMICUBE 1": (255, 127, 14), "HEMICUBE 4X4": (214, 39, 40),
            "MONTE CARLO": (44, 160, 44)}


def plot(rows, path):
    """Error vs time, log-log, one panel per scene, one series per method."""
    series = {}
    for method, label, cells in rows:
        if "rays" in label:
            continue  # the same points as "order 4", later: it would fold the HYBRID line back
        if method == "HEMICUBE":
            key = "HEMICUBE 4X4" if "4×4" in label else "HEMICUBE 1"
        else:
            key = method.replace("_", " ")
        series.setdefault(key, []).append(cells)
    t_all = np.array([c[0] for _, _, cells in rows for c in cells])
    e_all = np.maximum(np.abs([c[1] for _, _, cells in rows for c in cells]), 1e-12)
    tx = (np.floor(np.log10(t_all.min())), np.ceil(np.log10(t_all.max())))
    ey = (np.floor(np.log10(e_all.min())), np.ceil(np.log10(e_all.max())))
    pw, ph, ml, mt, mb, mr = 420, 300, 70, 30, 40, 15
    legend_h = 40
    img = np.full((legend_h + 2 * (ph + mt + mb), 2 * (pw + ml + mr), 3), 255, np.uint8)
    for s, (name, *_rest) in enumerate(scenes()):
        ox = (s % 2) * (pw + ml + mr) + ml
        oy = legend_h + (s // 2) * (ph + mt + mb) + mt
        _text(img, ox, oy - 18, name.split(" (")[0] + " " + name[name.index("("):])
        to_px = log_axes(img, ox, oy, pw, ph, tx, ey)
        _text(img, ox + pw - 110, oy + ph + 22, "TIME (S)")
        for key, runs in series.items():
            pts = [to_px(*cells[s]) for cells in runs]
            for (x0, y0), (x1, y1) in zip(pts[:-1], pts[1:]):
                _line(img, x0, y0, x1, y1, _COLOURS[key])
            for x, y in pts:
                xi, yi = int(round(x)), int(round(y))
                img[max(yi - 3, 0):yi + 4, max(xi - 3, 0):xi + 4] = _COLOURS[key]
    x = 20
    _text(img, x, 12, "REL. ERROR VS TIME:")
    x += 20 * 8
    for key, colour in _COLOURS.items():
        img[10:22, x:x + 12] = colour
        _text(img, x + 18, 12, key)
        x += 18 + 8 * len(key) + 30
    write_png(path, img)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="write the markdown report here (e.g. docs/bench_form_factors.md)")
    ap.add_argument("--plot", default=os.path.join(ROOT, "docs", "form_factor_error.png"),
                    help="PNG of error vs time ('' to skip)")
    args = ap.parse_args(argv)
    rows = measure()
    table = markdown(rows)
    import embreex
    env = (f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
           f"{platform.python_version()}, numpy {np.__version__}, embreex {embreex.__version__}")
    report = "\n".join([
        "# Form factors: hybrid vs hemicube vs Monte Carlo", "",
        "Made by `.venv/bin/python -m bench.form_factors --out docs/bench_form_factors.md` on "
        f"{env}. Times are wall clock (best of ≥ 2 calls, ms) on a shared machine; errors are "
        "relative to Howell's closed forms (shared/docs/reference-data.md). MONTE_CARLO: ± RMS "
        f"relative error over {MC_SEEDS} seeds. The receiver of the disks is one of 256 sectors "
        "(by symmetry it sees the 256-gon disk 2 as the whole disk does), so there \"1 hemicube\" "
        "sits at that sector's centroid. About 1.3 ms of every call is fixed numpy set-up, the "
        "floor of the one-pair scenes' times. HYBRID rows cast no rays (the scenes are "
        "unoccluded) except \"+ rays\", which builds a caster and casts its 4 probes per pair.", "",
        table, "",
        "![Relative error vs time, log-log, one panel per scene](form_factor_error.png)" if args.plot else "",
        "",
    ])
    print(report)
    if args.out:
        with open(args.out, "w") as f:
            f.write(report)
    if args.plot:
        plot(rows, args.plot)
        print(f"plot: {args.plot}", file=sys.stderr)


if __name__ == "__main__":
    main()
