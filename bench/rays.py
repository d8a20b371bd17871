"""Benchmark: shadow rays per second — raw embreex against what a bake sustains.

Run: ``.venv/bin/python -m bench.rays``

Raw: occlusion queries on random segments between points on the Cornell box's surfaces (the
bake's triangle mesh), straight into embreex (float32, one call per million rays) on one
thread, and through :class:`radiosity_baker.core.raycast.RayCaster` (float64 in, conversion and
threading included) on every core. Sustained: the rays a default Cornell box bake cast over the
seconds of its direct-light and form-factor stages (everything a ray needs: sampling, form
factors, bookkeeping). The gap between the two is the set-up work around the rays.
"""
import os
import time

import numpy as np

from radiosity_baker.core import BakeSettings, bake_scene
from radiosity_baker.core.demo_scenes import CORNELL_MATERIALS, cornell_box, to_scene
from radiosity_baker.core.hierarchy import build_hierarchy
from radiosity_baker.core.pipeline import auto_sizes
from radiosity_baker.core.raycast import RayCaster


def surface_points(tris, n, rng):
    """n random points on the triangles (area-weighted), pushed 1e-4 along their normals."""
    e1, e2 = tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    cross = np.cross(e1, e2)
    area = 0.5 * np.linalg.norm(cross, axis=1)
    k = rng.choice(len(tris), n, p=area / area.sum())
    u, v = rng.random((2, n))
    flip = u + v > 1
    u, v = np.where(flip, 1 - u, u), np.where(flip, 1 - v, v)
    p = tris[k, 0] + u[:, None] * e1[k] + v[:, None] * e2[k]
    nrm = cross[k] / np.linalg.norm(cross[k], axis=1, keepdims=True)
    return p + 1e-4 * nrm


def raw_throughput(n=2_000_000):
    """(rays/s of raw embreex occlusion on one thread, of RayCaster.visible on every core) on
    random segments between the Cornell box's surfaces."""
    rng = np.random.default_rng(0)
    scene = to_scene(cornell_box(), CORNELL_MATERIALS)
    settings = BakeSettings()
    element, patch = auto_sizes(scene, settings)
    h = build_hierarchy(scene, element, patch, depth=settings.max_depth)
    tris, _ = h.grid.triangles()
    a, b = surface_points(tris, n, rng), surface_points(tris, n, rng)

    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh
    emb = rtcore_scene.EmbreeScene()
    TriangleMesh(emb, tris.astype(np.float32))
    d = (b - a).astype(np.float32)
    dist = np.linalg.norm(d, axis=1).astype(np.float32)
    dirs = np.ascontiguousarray(d / dist[:, None])
    org = np.ascontiguousarray(a, dtype=np.float32)
    emb.run(org[:1000], dirs[:1000], dists=dist[:1000].copy(), query="OCCLUDED")   # warm up
    t = time.perf_counter()
    for i in range(0, n, 1_000_000):
        emb.run(org[i:i + 1_000_000], dirs[i:i + 1_000_000], dists=dist[i:i + 1_000_000].copy(),
                query="OCCLUDED")
    raw1 = n / (time.perf_counter() - t)

    caster = RayCaster(tris, 0)
    caster.visible(a[:1000], b[:1000])
    t = time.perf_counter()
    caster.visible(a, b)
    raw_all = n / (time.perf_counter() - t)
    caster.close()
    return raw1, raw_all, len(tris)


def main():
    n = 2_000_000
    raw1, raw_all, n_tris = raw_throughput(n)
    scene = to_scene(cornell_box(), CORNELL_MATERIALS)
    settings = BakeSettings()
    bake_scene(scene, settings.with_(max_shots=16))        # warm up
    t = time.perf_counter()
    report = bake_scene(scene, settings).report
    wall = time.perf_counter() - t
    print("| what | M rays/s | notes |\n|---|---:|---|")
    print(f"| embreex, raw occlusion, 1 thread | {raw1 / 1e6:.2f} | {n_tris} triangles, "
          f"{n / 1e6:.0f} M random segments between surface points |")
    print(f"| RayCaster.visible, {os.cpu_count()} threads | {raw_all / 1e6:.2f} | the same rays, "
          "float64 in, conversions included |")
    print(f"| Cornell box bake, sustained | {report.rays_per_second / 1e6:.2f} | "
          f"{report.rays / 1e6:.1f} M rays over the direct-light and form-factor stages; "
          f"{report.rays / wall / 1e6:.2f} M rays/s over the whole {wall:.2f} s bake |")


if __name__ == "__main__":
    main()
