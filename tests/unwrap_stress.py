"""Unwrap awkward meshes with xatlas, many times, while other threads cast rays: run as a
script by tests/test_unwrap_stress.py, so that a crash inside xatlas fails that test instead of
taking the whole run (or, in Blender, the user's session) down.

Usage: python unwrap_stress.py ROUNDS SEED — prints one line per mesh kind and 'ok'.
"""
import sys
import threading

import numpy as np

from radiosity_baker.core.errors import InvalidGeometryError
from radiosity_baker.core.lightmap import unwrap
from radiosity_baker.core.raycast import RayCaster


def sphere(n=40, m=20, radius=1.0):
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n, endpoint=False),
                       np.linspace(0.05, np.pi - 0.05, m))
    V = radius * np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)],
                          -1).reshape(-1, 3)
    T = []
    for j in range(m - 1):
        for i in range(n):
            a, b = j * n + i, j * n + (i + 1) % n
            T += [(a, b, b + n), (a, b + n, a + n)]
    return V, np.array(T)


def awkward(kind, rng):
    """(vertices, triangles) of one kind of mesh people bake."""
    if kind == "sphere":                      # a dense scan-like surface
        return sphere(64, 32)
    if kind == "duplicate faces":             # a surface modelled twice, and flipped
        V, T = sphere(12, 6)
        return V, np.concatenate([T, T, T[:, ::-1]])
    if kind == "non-manifold fan":            # 50 triangles on one edge
        V = [(0, 0, 0), (1, 0, 0)] + [(0.5, np.cos(a), np.sin(a)) for a in np.linspace(0, 6, 50)]
        return np.array(V, float), np.array([(0, 1, 2 + i) for i in range(50)])
    if kind == "scattered tiny":              # 500 loose millimetre triangles
        c = rng.random((500, 3)) * 10
        V = np.concatenate([c, c + [1e-3, 0, 0], c + [0, 1e-3, 0]])
        n = len(c)
        return V, np.array([(i, i + n, i + 2 * n) for i in range(n)])
    if kind == "unused vertices":
        V, T = sphere(10, 5)
        return np.concatenate([V, rng.random((100, 3))]), T
    if kind == "coincident and repeated":     # welded-looking corners, a repeated index
        V = np.array([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 0), (1, 1, 0)], float)
        return V, np.array([(0, 1, 2), (0, 2, 3), (4, 1, 5), (0, 1, 1)])
    if kind == "far from the origin":         # a room on a site plan, 50 km out
        V, T = sphere(24, 12)
        return V + [5e4, -3e4, 10.0], T
    if kind == "slivers":                     # a strip a micrometre wide
        x = np.linspace(0, 1, 200)
        V = np.concatenate([np.stack([x, 0 * x, 0 * x], 1), np.stack([x, 0 * x + 1e-6, 0 * x], 1)])
        n = len(x)
        T = [(i, i + 1, n + i) for i in range(n - 1)] + [(i + 1, n + i + 1, n + i) for i in range(n - 1)]
        return V, np.array(T)
    raise ValueError(kind)


KINDS = ("sphere", "duplicate faces", "non-manifold fan", "scattered tiny", "unused vertices",
         "coincident and repeated", "far from the origin", "slivers")


def _load(stop):
    """Embree ray casting on two threads meanwhile (the suite's machine was loaded)."""
    V, T = sphere(64, 32)
    caster = RayCaster(V[T], 2)
    rng = np.random.default_rng(1)
    while not stop.is_set():
        d = rng.normal(size=(1 << 16, 3))
        caster.intersect(np.zeros((len(d), 3)), d / np.linalg.norm(d, axis=1, keepdims=True))
    caster.close()


def main(rounds, seed):
    rng = np.random.default_rng(seed)
    stop = threading.Event()
    load = threading.Thread(target=_load, args=(stop,))
    load.start()
    outcome = {}
    try:
        for _ in range(rounds):
            for kind in KINDS:
                V, T = awkward(kind, rng)
                try:
                    atlas = unwrap([(V, T)], 8.0)
                except InvalidGeometryError:
                    outcome[kind] = "refused"
                    continue
                uv = atlas.uv[0]
                assert uv.shape == (len(T), 3, 2) and np.isfinite(uv).all(), kind
                assert (uv >= -1e-6).all() and (uv <= 1 + 1e-6).all(), kind
                outcome[kind] = f"{atlas.width}x{atlas.height}"
    finally:
        stop.set()
        load.join()
    for kind in KINDS:
        print(f"{kind}: {outcome[kind]}")
    print("ok")


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]))
