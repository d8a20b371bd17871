"""The one place embreex is imported: segment visibility and closest hits on one Embree scene.

Coordinates are re-centred and cast to float32 only here, at the Embree boundary.
"""
from concurrent.futures import ThreadPoolExecutor
import os

import numpy as np

from .errors import MissingDependencyError

_CHUNK = 1 << 17  # rays per embreex call: large enough to amortise the call, small for memory
_MIN_SPLIT = 1 << 13  # below this, one call on one thread beats the hand-off to the pool


def _spans(k, parts):
    bounds = np.linspace(0, k, parts + 1).astype(np.int64)
    return [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]


def _import_embree():
    try:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh
    except Exception as exc:  # pragma: no cover - depends on the installation
        raise MissingDependencyError(
            f"The ray tracer embreex (>= 4.4) could not be loaded ({exc}); reinstall the add-on "
            "or `pip install 'embreex>=4.4'`") from exc
    return rtcore_scene, TriangleMesh


class RayCaster:
    """Occlusion and closest-hit queries against all exported triangles.

    Parameters
    ----------
    triangles : (t, 3, 3) float64
        World-space triangles (quads split into two).
    threads : int
        Worker threads (embreex releases the GIL during a query); 0 = all cores.
    """

    def __init__(self, triangles, threads=0):
        rtcore_scene, TriangleMesh = _import_embree()
        self.centre = 0.5 * (triangles.reshape(-1, 3).min(0) + triangles.reshape(-1, 3).max(0))
        self._scene = rtcore_scene.EmbreeScene(robust=True)
        tris32 = np.ascontiguousarray(triangles - self.centre, dtype=np.float32)
        TriangleMesh(self._scene, tris32)
        self.threads = threads or os.cpu_count() or 1
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None
        self.rays_cast = 0
        # Commit the BVH now (the first query builds it) so later timings are queries only.
        self.visible(np.zeros((1, 3)) + self.centre, np.zeros((1, 3)) + self.centre + 1e-3)
        self.rays_cast = 0

    def _occluded_chunk(self, origins, targets):
        d = targets - origins
        dist = np.sqrt(np.einsum("ij,ij->i", d, d))
        # Unit directions so tfar is a length; zero-length segments are trivially visible.
        d /= np.where(dist > 0, dist, 1.0)[:, None]
        dirs = d.astype(np.float32)
        org = (origins - self.centre).astype(np.float32)
        tfar = dist.astype(np.float32)
        res = self._scene.run(org, dirs, dists=tfar, query="OCCLUDED")
        return (np.asarray(res) != 0) | (dist <= 0)  # True = visible (embreex: -1 free, 0 blocked)

    def visible(self, origins, targets):
        """Whether each segment origins[i] → targets[i] is free of geometry.

        Parameters
        ----------
        origins, targets : (k, 3) float64
            End points, already pushed off their surfaces by the caller.

        Returns
        -------
        (k,) bool
        """
        if len(origins) == 0:
            return np.zeros(0, bool)
        return self._run_chunked(self._occluded_chunk, origins, targets)

    def _intersect_chunk(self, origins, directions):
        # Unit directions so tfar is a length in scene units: normalised in float64, or in
        # float32 when they come as float32 (the gather rays: a quarter of this call's time).
        if directions.dtype == np.float32:
            norm = np.sqrt(np.einsum("ij,ij->i", directions, directions))
        else:
            norm = np.linalg.norm(directions, axis=1)
        dirs = np.ascontiguousarray(directions / np.where(norm > 0, norm, 1.0)[:, None], dtype=np.float32)
        org = np.ascontiguousarray(origins - self.centre, dtype=np.float32)
        res = self._scene.run(org, dirs, query="INTERSECT", output=1)
        prim = np.asarray(res["primID"]).astype(np.int64)
        prim[norm <= 0] = -1
        t = np.where(prim >= 0, np.asarray(res["tfar"], dtype=np.float64), np.inf)
        return prim, t, np.asarray(res["u"]), np.asarray(res["v"])

    def intersect(self, origins, directions, barycentric=False):
        """Closest hit along each ray origins[i] + t·directions[i], t ≥ 0.

        Parameters
        ----------
        origins : (k, 3) float64
            Ray origins, already pushed off their surfaces by the caller (Embree's tnear is 0).
        directions : (k, 3) float64
            Ray directions; normalised here, so need not be unit length. A zero direction misses.

        Returns
        -------
        prim : (k,) int64
            Index into the ``triangles`` the caster was built from, −1 on a miss.
        t : (k,) float64
            Distance to the hit along the unit direction (scene units), ``inf`` on a miss.
        u, v : (k,) float32, only with ``barycentric``
            The hit's weights on the triangle's second and third vertex.
        """
        if len(origins) == 0:
            out = np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.float32), np.zeros(0, np.float32)
        else:
            out = self._run_chunked(self._intersect_chunk, origins, directions)
        return out if barycentric else out[:2]

    def _run_chunked(self, chunk_fn, a, b):
        """chunk_fn over row spans of (a, b), threaded for big batches; results concatenated."""
        k = len(a)
        self.rays_cast += k
        # One embreex call per part; big batches are split over the worker threads.
        parts = max(-(-k // _CHUNK), self.threads if k >= _MIN_SPLIT else 1)
        spans = _spans(k, parts)
        if parts == 1 or self._pool is None:
            results = [chunk_fn(a[i:j], b[i:j]) for i, j in spans]
        else:
            results = list(self._pool.map(lambda ij: chunk_fn(a[ij[0]:ij[1]], b[ij[0]:ij[1]]), spans))
        if isinstance(results[0], tuple):
            return tuple(np.concatenate(parts_) for parts_ in zip(*results))
        return np.concatenate(results)

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(wait=False)
            self._pool = None
