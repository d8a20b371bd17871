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
    # The rest of the background takes the covered texels' mean (deep mip levels stay lit).
    rest = dilate(img, mask, 1, fill_rest=True)
    assert np.array_equal(rest[:, 1:5][1:5], out[:, 1:5][1:5])
    assert np.allclose(rest[0, 0], img[2:4, 2:4].reshape(-1, 3).mean(axis=0))


def test_an_atlas_too_big_is_refused_with_the_density_that_fits():
    v, t = box_triangles(size=(50.0, 50.0, 10.0))
    with pytest.raises(InvalidSettingsError, match="texels/m"):
        unwrap([(v, t)], texels_per_metre=200, max_size=1024)
    with pytest.raises(InvalidSettingsError, match="positive"):
        unwrap([(v, t)], texels_per_metre=0)


# --------------------------------------------------------------------------------------------
# Baking texels (core, no Blender)
# --------------------------------------------------------------------------------------------

from radiosity_baker.core import BakeSettings, Lights, bake_scene  # noqa: E402
from radiosity_baker.core.lightmap import bake_lightmaps, face_triangles, unwrap_objects  # noqa: E402
from radiosity_baker.core.scene import POINT  # noqa: E402


def _baked_room(lights=Lights(), lamp=True, density=16.0, black_walls=False, **settings):
    specs, mats = ds.shadow_room(1, 1)
    if black_walls:   # nothing but the floor reflects: the floor shows direct light only
        mats = {n: ((0.0,) * 3 if n != "Floor" else r, e) for n, (r, e) in mats.items()}
    if not lamp:
        specs = [s for s in specs if s.name != "Lamp"]
    st = BakeSettings(lightmap_density=density, **settings)
    result = bake_scene(ds.to_scene(specs, mats, lights), st)
    target, _ = unwrap_objects(result.scene.geometry, range(len(specs)), st)
    return result, target, st


def _texel_points(result, target):
    px = target.uv * np.array([target.width, target.height])
    tex = rasterize(px, target.width, target.height)
    corners = result.scene.geometry.corners()[target.face[:, None], target.corner]
    return tex, np.einsum("nk,nkj->nj", tex.bary, corners[tex.triangle])


def test_face_triangles_split_quads_like_blender():
    v, t = box_triangles()
    specs = ds.closed_box(size=(1, 1, 1), resolution=1)
    scene = ds.to_scene(specs, {"Box": ((0.5,) * 3, (0.0,) * 3)})
    face, corner = face_triangles(scene.geometry, np.arange(scene.geometry.n_faces))
    assert len(face) == 12 and (np.bincount(face) == 2).all()
    assert {tuple(c) for c in corner} == {(0, 1, 2), (0, 2, 3)}


def test_lightmap_texels_agree_with_the_solution_and_stay_finite():
    """Texel by texel the lightmap is the element solution with sharper direct light: its mean
    over each object matches the interpolated solution's within 5 % (the ceiling's hot spot
    over the lamp is sharper per texel than over elements) and within 2 % over the room, nothing
    is NaN, and the atlas covers the surfaces at the requested density."""
    result, target, st = _baked_room()
    lm = bake_lightmaps(result, [target], st)[0]
    assert np.isfinite(lm.image).all() and (lm.image >= 0).all()
    tex, points = _texel_points(result, target)
    ours = lm.image[tex.y, tex.x]
    face = target.face[tex.triangle]
    ref = result.radiance_at(face, points)
    geo = result.scene.geometry
    obj = geo.face_object[face]
    for k, name in enumerate(geo.object_names):
        sel = obj == k
        if name == "Lamp":
            assert np.allclose(ours[sel], 60.0)
            continue
        assert luminance(ours[sel]).mean() == pytest.approx(luminance(ref[sel]).mean(), rel=0.05), name
    room = obj != geo.object_names.index("Lamp")
    assert luminance(ours[room]).mean() == pytest.approx(luminance(ref[room]).mean(), rel=0.02)
    _, area = geo.face_normals_and_areas()
    assert lm.mask.sum() == pytest.approx(area.sum() * 16.0 ** 2, rel=0.1)
    # The padding and the background carry light: no black for filtering or mip-maps to fetch.
    assert luminance(lm.image[~lm.mask]).min() > 0


def luminance(rgb):
    return np.asarray(rgb) @ np.array([0.2126, 0.7152, 0.0722])


def test_a_hard_shadow_is_as_sharp_as_the_texels():
    """A point light (no size) over a box on the floor: across the shadow edge the floor goes
    from 90 % to 10 % of its light within 2 texels — direct light is gathered per texel, not
    interpolated over elements (which are 12× larger here). Only the floor reflects, so what
    it shows is that direct light alone."""
    light = Lights.concat([{"names": "Bulb", "kind": POINT, "position": (1.0, 1.1, 2.2),
                            "direction": (0.0, 0.0, -1.0), "axis_u": (1.0, 0.0, 0.0),
                            "axis_v": (0.0, 1.0, 0.0), "power": (400.0, 400.0, 400.0)}])
    density = 32.0
    result, target, st = _baked_room(light, lamp=False, density=density, element_size=0.4,
                                     black_walls=True)
    lm = bake_lightmaps(result, [target], st)[0]
    tex, points = _texel_points(result, target)
    floor = result.scene.geometry.object_names.index("Floor")
    on_floor = result.scene.geometry.face_object[target.face[tex.triangle]] == floor
    # Box A's top edge x = 0.7, z = 0.6 (y 0.8–1.4) throws a shadow edge on the floor along y
    # through the box's middle at x = 1 − 0.3 · 2.2 / 1.6 = 0.5875.
    strip = on_floor & (np.abs(points[:, 1] - 1.1) < 0.05) & (points[:, 0] < 0.69)
    x, lum = points[strip, 0], luminance(lm.image[tex.y[strip], tex.x[strip]])
    order = np.argsort(x)
    x, lum = x[order], lum[order]
    edge = 1.0 - 0.3 * 2.2 / 1.6
    lit = lum[x < edge - 0.1].min()
    dark = lum[(x > edge + 0.04) & (x < 0.68)].max()
    assert dark < 0.5 * lit
    bright = x[lum > dark + 0.9 * (lit - dark)]
    dim = x[lum < dark + 0.1 * (lit - dark)]
    width = dim[dim > edge - 0.2].min() - bright[bright < edge + 0.2].max()
    assert width <= 2.0 / density + 1e-6, f"10–90 % edge width {width * density:.2f} texels"
    assert abs(0.5 * (dim[dim > edge - 0.2].min() + bright[bright < edge + 0.2].max()) - edge) < 1.5 / density


def test_samples_under_a_box_are_moved_out_and_enclosed_texels_stay_dark():
    """Floor texels whose centre lies just under a box's wall (within their own footprint) are
    moved out into the room; texels well under the box take no light from the element corners
    outside it: they are black with progressive refinement, and with Gauss-Seidel (whose element
    near field lets ~3 % of the floor's light under the box) no brighter than the solution's
    own receivers there."""
    for solver in ("PROGRESSIVE", "GAUSS_SEIDEL"):
        result, target, st = _baked_room(density=16.0, solver=solver)
        lm = bake_lightmaps(result, [target], st)[0]
        assert lm.moved > 0
        tex, points = _texel_points(result, target)
        floor = result.scene.geometry.object_names.index("Floor")
        on_floor = result.scene.geometry.face_object[target.face[tex.triangle]] == floor
        inner = on_floor & (points[:, 0] > 0.8) & (points[:, 0] < 1.2) & \
            (points[:, 1] > 0.9) & (points[:, 1] < 1.3)                    # well under box A
        assert inner.sum() > 10
        h = result.hierarchy
        p = h.receiver_point
        under = (np.abs(p[:, 2]) < 1e-3) & (h.receiver_normal[:, 2] > 0.5) & \
            (p[:, 0] > 0.72) & (p[:, 0] < 1.28) & (p[:, 1] > 0.82) & (p[:, 1] < 1.38)
        solution_under = luminance(result.solution.receiver_radiance[under]).max(initial=0.0)
        floor_mean = luminance(lm.image[tex.y[on_floor], tex.x[on_floor]]).mean()
        got = luminance(lm.image[tex.y[inner], tex.x[inner]]).max()
        if solver == "PROGRESSIVE":
            assert got < 1e-6
        assert got <= solution_under * 1.01 + 1e-9 and got < 0.05 * floor_mean, solver
        # Just inside box A's walls (x 0.7–1.3, y 0.8–1.4), within the probes' reach.
        inside = on_floor & (points[:, 0] > 0.7) & (points[:, 0] < 1.3) & \
            (points[:, 1] > 0.8) & (points[:, 1] < 1.4)
        gap = np.min(np.abs(points[:, :2, None] - np.array([[0.7, 1.3], [0.8, 1.4]])[None]),
                     axis=(1, 2))
        rim = inside & (gap < 0.7 / 16)
        assert rim.sum() >= 4
        assert luminance(lm.image[tex.y[rim], tex.x[rim]]).min() > 0.2 * floor_mean


def test_both_sides_of_a_uv_seam_agree(monkeypatch):
    """A welded tube must be cut somewhere to lie flat: along that seam, the light looked up
    bilinearly in one chart equals the other chart's within 2 % (stitched), where the unstitched
    texels differ by more."""
    from radiosity_baker.core import lightmap as lm_mod
    specs, mats = ds.shadow_room(1, 1)
    specs = [s for s in specs if not s.name.startswith("Box")]
    v, q = ds.tube((1.5, 1.1), 0.35, 0.0, 1.2, segments=24, rings=3)
    specs.append(ds.MeshSpec("Tube", v, q, "Box"))
    light = Lights.concat([{"names": "Bulb", "kind": POINT, "position": (2.6, 2.2, 1.4),
                            "direction": (0.0, 0.0, -1.0), "axis_u": (1.0, 0.0, 0.0),
                            "axis_v": (0.0, 1.0, 0.0), "power": (300.0, 300.0, 300.0),
                            "radius": 0.1}])
    st = BakeSettings(lightmap_density=48.0)
    result = bake_scene(ds.to_scene(specs, mats, light), st)
    tube = result.scene.geometry.object_names.index("Tube")
    target, _ = unwrap_objects(result.scene.geometry, [tube], st)
    ua, ub = lm_mod.seam_edges(result.scene.geometry, target,
                               result.shown_side(target.face))
    assert len(ua) >= 3                      # the tube's cut runs up its rings

    def mismatch(image):
        t = np.linspace(0.05, 0.95, 19)[:, None, None]
        pa = (ua[None, :, 0] * (1 - t) + ua[None, :, 1] * t).reshape(-1, 2)
        pb = (ub[None, :, 0] * (1 - t) + ub[None, :, 1] * t).reshape(-1, 2)
        H, W = image.shape[:2]
        ia, wa = lm_mod._bilinear_taps(pa, W, H)
        ib, wb = lm_mod._bilinear_taps(pb, W, H)
        flat = image.reshape(H * W, 3)
        la = luminance(np.einsum("nk,nkc->nc", wa, flat[ia]))
        lb = luminance(np.einsum("nk,nkc->nc", wb, flat[ib]))
        return np.abs(la - lb) / np.maximum(0.5 * (la + lb), 1e-12)

    stitched = bake_lightmaps(result, [target], st)[0]
    monkeypatch.setattr(lm_mod, "stitch_seams", lambda image, mask, a, b: image)
    plain = bake_lightmaps(result, [target], st)[0]
    assert mismatch(stitched.image).max() <= 0.02, mismatch(stitched.image).max()
    assert mismatch(plain.image).max() > 0.02      # the test can tell
    # Stitching only evens out the seam: the rest of the image is the same light.
    far = np.abs(stitched.image - plain.image).max(axis=2) > 1e-9
    assert far.sum() < 0.1 * stitched.mask.sum()
