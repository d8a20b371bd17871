"""Thin clear glass: panes that light passes straight through, less their Fresnel reflection.

A window's pane is not a diffuse surface: read as one it was opaque grey (a Glass BSDF: the
floor 0.17 × the open window's) or, with Principled's transmission taken as absence, nothing at
all (1.5 ×). Glass faces therefore leave the radiosity geometry (no patches, no receivers) and
are kept here: each ray from a receiver to a light or to the sky that crosses a pane carries the
pane's transmittance at the angle it crosses, per crossing, times the glass colour. A pane
modelled as a single plane is a sheet of glass: both its faces, (1 − R)/(1 + R) with the light
reflected between them (0.923 at normal incidence for n = 1.5, less at grazing angles); a pane
modelled as a closed box is crossed twice, 1 − R(θ) each (0.96 × 0.96), as Cycles renders it.
"""
from dataclasses import dataclass

import numpy as np

#: Most panes one ray is followed through (double glazing modelled as two boxes: 4).
MAX_CROSSINGS = 4


def fresnel_reflectance(cos_i, ior):
    """Unpolarised Fresnel reflectance of a dielectric interface at incidence cosine ``cos_i``
    (from either side: total internal reflection cannot occur in a thin pane's straight path)."""
    cos_i = np.clip(np.abs(cos_i), 0.0, 1.0)
    eta = np.asarray(ior, np.float64)
    sin_t2 = (1.0 - cos_i ** 2) / eta ** 2
    cos_t = np.sqrt(np.clip(1.0 - sin_t2, 0.0, 1.0))
    rs = (cos_i - eta * cos_t) / np.maximum(cos_i + eta * cos_t, 1e-300)
    rp = (eta * cos_i - cos_t) / np.maximum(eta * cos_i + cos_t, 1e-300)
    return np.clip(0.5 * (rs ** 2 + rp ** 2), 0.0, 1.0)


@dataclass(frozen=True)
class Glass:
    """The scene's glass triangles.

    Attributes
    ----------
    triangles : (g, 3, 3) float64 — world-space triangles
    colour : (g, 3) float64 — transmission colour (Glass BSDF's Color, Principled's Base Color)
    ior : (g,) float64
    sheet : (g,) bool — a single-plane pane (both interfaces in one crossing), not one side of
        a closed one
    names : tuple of str — the objects they came from (for messages)
    """

    triangles: np.ndarray
    colour: np.ndarray
    ior: np.ndarray
    sheet: np.ndarray
    names: tuple = ()

    def __len__(self):
        return len(self.triangles)


class GlassCaster:
    """Transmittance of segments through the panes of a :class:`Glass`."""

    def __init__(self, glass, threads=0):
        from .raycast import RayCaster
        self.glass = glass
        self.caster = RayCaster(glass.triangles, threads)
        t = glass.triangles
        n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        self.normal = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)

    def transmittance(self, origins, targets):
        """(k, 3) the share of light, per band, that passes every pane between ``origins`` and
        ``targets`` (k, 3) each: 1 where the segment crosses none."""
        org = np.asarray(origins, np.float64).copy()
        seg = np.asarray(targets, np.float64) - org
        length = np.linalg.norm(seg, axis=1)
        d = seg / np.maximum(length, 1e-300)[:, None]
        out = np.ones((len(org), 3))
        left = length.copy()
        live = np.flatnonzero(left > 0)
        for _ in range(MAX_CROSSINGS):
            if not len(live):
                break
            prim, t = self.caster.intersect(org[live], d[live])
            hit = (prim >= 0) & (t < left[live])
            live, prim, t = live[hit], prim[hit], t[hit]
            if not len(live):
                break
            cos = np.einsum("kj,kj->k", d[live], self.normal[prim])
            R = fresnel_reflectance(cos, self.glass.ior[prim])
            T = np.where(self.glass.sheet[prim], (1.0 - R) / (1.0 + R), 1.0 - R)
            out[live] *= T[:, None] * self.glass.colour[prim]
            step = t + 1e-6 * np.maximum(length[live], 1.0)
            org[live] += d[live] * step[:, None]
            left[live] -= step
        return out

    def close(self):
        self.caster.close()


#: Rec. 709 luminance weights (they sum to 1): a lamp's or the sun's light is colour-free per
#: unit of its power, so a pane's colour reaches it by its luminance.
_LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


class GlazedCaster:
    """A :class:`~core.raycast.RayCaster` whose :meth:`visible` is the share of light a segment
    passes: 0 where something opaque is in the way, else the panes' transmittance (luminance)."""

    def __init__(self, caster, glass_caster):
        self._caster = caster
        self.glass = glass_caster

    def visible(self, origins, targets):
        vis = self._caster.visible(origins, targets)
        out = vis.astype(np.float64)
        idx = np.flatnonzero(vis)
        if len(idx):
            org = np.asarray(origins)[idx]
            tgt = np.asarray(targets)[idx]
            out[idx] = self.glass.transmittance(org, tgt) @ _LUMINANCE
        return out

    def __getattr__(self, name):
        return getattr(self._caster, name)


def glazed(caster, glass_caster):
    """``caster`` seeing through ``glass_caster``'s panes, or ``caster`` itself without any."""
    return caster if glass_caster is None else GlazedCaster(caster, glass_caster)


def glass_caster(scene, threads=0):
    """A :class:`GlassCaster` of ``scene``'s panes, or None without any."""
    glass = getattr(scene, "glass", None)
    return GlassCaster(glass, threads) if glass is not None and len(glass) else None
