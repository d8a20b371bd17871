"""Textured albedo: an image that drives a material's diffuse colour, averaged over elements.

A material's reflectance may vary over its surface: ``ρ(uv) = reflectance + weight · (T(uv) −
mean T)`` where ``T`` is an :class:`AlbedoTexture`'s image (already passed through the colour
nodes between it and the shader) and ``reflectance`` is the material's mean reflectance, so code
that ignores textures still sees the right mean. The solve needs one albedo per element (its
light is one value per element corner): each element takes the mean of the texture over its
area, sampled at a fixed stratified pattern through the face's UVs — a red carpet bleeds red, a
checker floor bleeds its mean.
"""
from dataclasses import dataclass, replace

import numpy as np

from .formfactor import sample_polygons

#: Texture samples per element (a 4 × 4 stratified pattern, the same for every element).
SAMPLES_PER_SIDE = 4
#: Highest albedo a textured element may reach (the solve needs ρ + τ < 1).
MAX_ALBEDO = 0.999


@dataclass(frozen=True)
class AlbedoTexture:
    """An image scaling a material's diffuse reflectance.

    Attributes
    ----------
    name : str — the image's name, for messages
    pixels : (H, W, 3) float32 — linear values, row 0 at v = 0 (Blender's pixel order)
    weight : (3,) float64 — reflectance per unit of the image
    mean : (3,) float64 — the image's mean (over its pixels)
    """

    name: str
    pixels: np.ndarray
    weight: np.ndarray
    mean: np.ndarray

    def sample(self, uv):
        """(k, 3) the image at ``uv`` (k, 2): nearest pixel, repeating outside [0, 1)."""
        H, W = self.pixels.shape[:2]
        x = np.floor(np.mod(uv[:, 0], 1.0) * W).astype(np.int64) % W
        y = np.floor(np.mod(uv[:, 1], 1.0) * H).astype(np.int64) % H
        return self.pixels[y, x].astype(np.float64)


def _pattern():
    n = SAMPLES_PER_SIDE
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    return np.stack([(i.ravel() + 0.5) / n, (j.ravel() + 0.5) / n], axis=1)


def receiver_uv(h, face_uv):
    """(R0, 2) the UV of every side-0 receiver, interpolated from its face's corner UVs."""
    grid = h.grid
    W = grid.width
    key = h.receiver_key
    f = key // (W * W)
    A = (key // W) % W
    B = key % W
    u = (A / (grid.nu[f] * grid.scale))[:, None]
    v = (B / (grid.nv[f] * grid.scale))[:, None]
    c = face_uv[f]
    quad = (1 - u) * (1 - v) * c[:, 0] + u * (1 - v) * c[:, 1] + u * v * c[:, 2] + (1 - u) * v * c[:, 3]
    tri = c[:, 0] + u * (c[:, 1] - c[:, 0]) + v * (c[:, 2] - c[:, 0])
    return np.where(grid.is_quad[f][:, None], quad, tri)


def element_albedo(h, scene):
    """(E0, 3) the mean reflectance over every side-0 element, or None where no material of
    ``scene`` has a texture."""
    mats, geo = scene.materials, scene.geometry
    textures = mats.textures or ()
    if geo.face_uv is None or not any(t is not None for t in textures):
        return None
    E0 = h.n_elements // 2
    face = h.element_face[:E0]
    mat = geo.face_material[face]
    rho = mats.reflectance[mat].copy()
    r_uv = receiver_uv(h, geo.face_uv)
    poly = r_uv[h.element_vertices[:E0]]                                   # (E0, 4, 2)
    quad = h.element_nverts[:E0] == 4
    pattern = _pattern()
    for m, tex in enumerate(textures):
        if tex is None:
            continue
        sel = np.flatnonzero(mat == m)
        if len(sel) == 0:
            continue
        pts = sample_polygons(poly[sel], quad[sel], pattern)                 # (k, s, 2)
        t = tex.sample(pts.reshape(-1, 2)).reshape(len(sel), len(pattern), 3).mean(axis=1)
        rho[sel] = mats.reflectance[m] + tex.weight * (t - tex.mean)
    tau = mats.transmittance[mat]
    return np.clip(rho, 0.0, np.maximum(MAX_ALBEDO - tau, 0.0))


def with_textures(h, scene):
    """``h`` with the receivers' and patches' reflectance averaged from the textured elements
    around them (area-weighted), or ``h`` itself where nothing is textured."""
    rho_e = element_albedo(h, scene)
    if rho_e is None:
        return h
    E0 = h.n_elements // 2
    R0 = h.n_receivers // 2
    P0 = h.n_patches // 2
    area = h.element_area[:E0]
    verts = h.element_vertices[:E0]
    nv = h.element_nverts[:E0]
    acc = np.zeros((R0, 3))
    wsum = np.zeros(R0)
    for k in range(4):
        use = k < nv
        np.add.at(acc, verts[use, k], area[use, None] * rho_e[use])
        np.add.at(wsum, verts[use, k], area[use])
    r_rho = np.where(wsum[:, None] > 0, acc / np.maximum(wsum, 1e-300)[:, None], h.receiver_rho[:R0])
    patch = h.element_patch[:E0]
    p_acc = np.stack([np.bincount(patch, area * rho_e[:, c], minlength=P0) for c in range(3)], 1)
    p_area = np.bincount(patch, area, minlength=P0)
    p_rho = np.where(p_area[:, None] > 0, p_acc / np.maximum(p_area, 1e-300)[:, None],
                     h.patch_rho[:P0])
    return replace(h, receiver_rho=np.concatenate([r_rho, r_rho]),
                   patch_rho=np.concatenate([p_rho, p_rho]))


def albedo_at(scene, face, bary, corner):
    """(n, 3) the reflectance at points of faces ``face`` (n,) given by barycentric weights
    ``bary`` (n, 3) of face corners ``corner`` (n, 3): the texture's value there (a lightmap
    texel shows it sharp), or the material's reflectance where the face is not textured."""
    mats, geo = scene.materials, scene.geometry
    mat = geo.face_material[face]
    rho = mats.reflectance[mat].copy()
    if geo.face_uv is None or not mats.textures:
        return rho
    uv = np.einsum("nk,nkj->nj", bary, geo.face_uv[face[:, None], corner])
    for m, tex in enumerate(mats.textures):
        if tex is None:
            continue
        sel = np.flatnonzero(mat == m)
        if len(sel):
            rho[sel] = mats.reflectance[m] + tex.weight * (tex.sample(uv[sel]) - tex.mean)
    tau = mats.transmittance[mat]
    return np.clip(rho, 0.0, np.maximum(MAX_ALBEDO - tau, 0.0))
