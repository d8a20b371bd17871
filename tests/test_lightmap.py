"""Lightmap atlas pieces (core, no Blender): xatlas unwrap, texel rasterisation, dilation."""
import numpy as np
import pytest

from radiosity_baker.core import demo_scenes as ds
from radiosity_baker.core.errors import InvalidSettingsError
from radiosity_baker.core.lightmap import dilate, rasterize, unwrap


def box_triangles(size=(2.0, 3.0, 1.5)):
    """A closed box as one triangle mesh: (vertices (V, 3), triangles (T, 3))."""
    verts, tris, off = [], [], 0
    for spec in ds.closed_box(size=size, resolution=1):
        f = spec.faces[0]
        verts.append(spec.vertices)
        tris += [[f[0] + off, f[1] + off, f[2] + off], [f[0] + off, f[2] + off, f[3] + off]]
        off += len(spec.vertices)
    return np.concatenate(verts), np.array(tris, np.int64)


def triangle_areas(p):
    """(T,) areas of triangles (T, 3, d), d = 2 or 3."""
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    if p.shape[-1] == 2:
        return 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    return 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)


def test_unwrap_keeps_the_requested_texel_density():
    v, t = box_triangles()
    atlas = unwrap([(v, t)], texels_per_metre=32, padding=2)
    uv = atlas.uv[0]
    assert uv.shape == (len(t), 3, 2) and (uv >= 0).all() and (uv <= 1).all()
    texel_area = triangle_areas(atlas.pixels(0))
    world_area = triangle_areas(v[t])
    assert np.allclose(texel_area / world_area, 32.0 ** 2, rtol=0.05)
    # All six faces fit, with room for padding: the atlas holds at least their texels.
    assert atlas.width * atlas.height >= world_area.sum() * 32 ** 2


def test_rasterize_counts_the_centres_inside_a_triangle_exactly():
    # Right triangle with legs of 4 texels: centres (x + ½, y + ½) with x + y ≤ 3 → 10 texels.
    tri = np.array([[[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]]])
    tex = rasterize(tri, 8, 8)
    assert len(tex.x) == 10
    assert ((tex.x + tex.y) <= 3).all()
    # Barycentrics reproduce the centres.
    centre = np.einsum("nk,kj->nj", tex.bary, tri[0])
    assert np.allclose(centre, np.stack([tex.x + 0.5, tex.y + 0.5], axis=1))


def test_a_square_split_in_two_covers_each_texel_once():
    # Centres on the shared diagonal belong to exactly one of the two triangles.
    sq = np.array([[[0, 0], [5, 0], [5, 5]], [[0, 0], [5, 5], [0, 5]]], np.float64)
    tex = rasterize(sq, 5, 5)
    assert len(tex.x) == 25
    assert len(np.unique(tex.y * 5 + tex.x)) == 25
    assert set(np.unique(tex.triangle)) == {0, 1}


def test_box_texels_lie_on_the_box_and_cover_its_area():
    v, t = box_triangles()
    atlas = unwrap([(v, t)], texels_per_metre=20, padding=2)
    tex = rasterize(atlas.pixels(0), atlas.width, atlas.height)
    world = tex.interpolate(v[t])                                   # (n, 3) texel positions
    half = np.array([1.0, 1.5, 0.75])
    assert (np.abs(world) <= half + 1e-9).all()
    on_face = np.isclose(np.abs(world), half, atol=1e-9).any(axis=1)
    assert on_face.all()
    # Covered texels ≈ surface area × density² (texels cut by chart borders make the difference).
    area = triangle_areas(v[t]).sum()
    assert len(tex.x) == pytest.approx(area * 20 ** 2, rel=0.1)
    # Charts keep their padding: texels of different faces are never 8-neighbours.
    face_of = tex.triangle // 2
    grid = np.full((atlas.height, atlas.width), -1)
    grid[tex.y, tex.x] = face_of
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            a = grid[max(dy, 0):atlas.height + min(dy, 0), max(dx, 0):atlas.width + min(dx, 0)]
            b = grid[max(-dy, 0):atlas.height + min(-dy, 0), max(-dx, 0):atlas.width + min(-dx, 0)]
            both = (a >= 0) & (b >= 0)
            assert (a[both] == b[both]).all()


def test_dilate_fills_the_padding_and_keeps_covered_texels():
    img = np.zeros((6, 6, 3))
    mask = np.zeros((6, 6), bool)
    mask[2:4, 2:4] = True
    img[2:4, 2:4] = [[[1, 2, 3], [3, 2, 1]], [[1, 1, 1], [5, 5, 5]]]
    out = dilate(img, mask, 1)
    assert np.array_equal(out[2:4, 2:4], img[2:4, 2:4])
    assert np.allclose(out[1, 1], img[2, 2])                  # corner: its one covered neighbour
    assert np.allclose(out[1, 2], (img[2, 2] + img[2, 3]) / 2)
    assert (out[0] == 0).all() and (out[:, 0] == 0).all()      # one ring only
    assert np.isfinite(dilate(img, mask, 10)).all() and (dilate(img, mask, 10) > 0).any(axis=2).all()


def test_an_atlas_too_big_is_refused_with_the_density_that_fits():
    v, t = box_triangles(size=(50.0, 50.0, 10.0))
    with pytest.raises(InvalidSettingsError, match="texels/m"):
        unwrap([(v, t)], texels_per_metre=200, max_size=1024)
    with pytest.raises(InvalidSettingsError, match="positive"):
        unwrap([(v, t)], texels_per_metre=0)
