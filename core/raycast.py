"""The one place embreex is imported: segment visibility on one Embree scene per bake.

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
    """Occlusion queries between point pairs against all exported triangles.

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
        d = (targets - origins).astype(np.float32)
        dist = np.linalg.norm(d, axis=1).astype(np.float32)
        # Unit directions so tfar is a length; zero-length segments are trivially visible.
        safe = np.where(dist > 0, dist, 1.0).astype(np.float32)
        dirs = np.ascontiguousarray(d / safe[:, None], dtype=np.float32)
        org = np.ascontiguousarray(origins - self.centre, dtype=np.float32)
        tfar = np.ascontiguousarray(dist, dtype=np.float32)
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
        k = len(origins)
        self.rays_cast += k
        if k == 0:
            return np.zeros(0, bool)
        # One embreex call per part; big batches are split over the worker threads.
        parts = max(-(-k // _CHUNK), self.threads if k >= _MIN_SPLIT else 1)
        if parts == 1 or self._pool is None:
            return np.concatenate([self._occluded_chunk(origins[a:b], targets[a:b])
                                   for a, b in _spans(k, parts)])
        spans = _spans(k, parts)
        return np.concatenate(list(self._pool.map(
            lambda ab: self._occluded_chunk(origins[ab[0]:ab[1]], targets[ab[0]:ab[1]]), spans)))

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(wait=False)
            self._pool = None
