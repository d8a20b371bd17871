"""Lightmaps through real Blender: against Cycles' image bake, seams, and the user's data."""
import os

import bpy
import numpy as np
import pytest

import radiosity_baker
from radiosity_baker.core import demo_scenes as ds
from radiosity_baker.core.errors import RadiosityError
from radiosity_baker.operators import adapter, demo
from conftest import blend_hash, luminance, relative_rmse
import lightmap_oracle
from scenes import add_light

UV = adapter.LIGHTMAP_UV


def _profile(x, values, lo, hi, step):
    """Mean of ``values`` in bins of ``step`` along ``x`` over [lo, hi): (centres, means)."""
    edges = np.arange(lo, hi + 1e-9, step)
    idx = np.digitize(x, edges) - 1
    ok = (idx >= 0) & (idx < len(edges) - 1)
    means = np.array([values[ok & (idx == i)].mean() for i in range(len(edges) - 1)])
    return 0.5 * (edges[:-1] + edges[1:]), means


def _crossing(x, prof, level):
    """First x (from the left) where a falling profile passes ``level``, interpolated."""
    for i in range(len(prof) - 1):
        if prof[i] >= level > prof[i + 1]:
            return x[i] + (prof[i] - level) / (prof[i] - prof[i + 1]) * (x[i + 1] - x[i])
    return np.nan


def test_lightmap_matches_cycles_texel_by_texel(fresh_blend):
    """The coarse demo room (walls of one quad, boxes under a ceiling light) at 16 texels/m:
    luminance relative RMSE ≤ 5 % against Cycles' COMBINED image bake at 256 spp on the same UV
    layer and resolution, and the shadow edge of a box where Cycles puts it (≤ 2 texels)."""
    objects = demo.lightmap_room_scene()
    density = 16.0
    report = radiosity_baker.bake(bpy.context.scene, output="LIGHTMAP", lightmap_shared=True,
                                  lightmap_density=density)
    ours = lightmap_oracle.read_image(report.lightmaps[0])
    H, W = ours.shape[:2]
    cyc = lightmap_oracle.bake_image(objects, UV, W, H, samples=256)
    texels = {o.name: lightmap_oracle.texel_world(o, UV, W, H) for o in objects}
    x = np.concatenate([t[0] for t in texels.values()])
    y = np.concatenate([t[1] for t in texels.values()])
    assert report.lightmap_texels == len(x)
    err = relative_rmse(ours[y, x], cyc[y, x])
    assert err <= 0.05, f"lightmap vs Cycles 256 spp: {err:.2%}"
    # Most of that is where the two differ on purpose: a floor texel whose footprint runs under
    # a box wall is moved out and shows the light beside the box, where Cycles averages in the
    # dark under it (a dark fringe under bilinear filtering). Away from those the error is
    # Cycles' own noise (2.8 % at 256 spp) and little else.
    fx, fy, fw = texels["Floor"]
    step = 1.0 / density
    contact = np.zeros(len(fx), bool)
    for x0, y0, x1, y1 in [(0.7, 0.8, 1.3, 1.4), (1.8, 1.6, 2.2, 2.3)]:
        near = (fw[:, 0] > x0 - step) & (fw[:, 0] < x1 + step) & \
            (fw[:, 1] > y0 - step) & (fw[:, 1] < y1 + step)
        deep = (fw[:, 0] > x0 + step) & (fw[:, 0] < x1 - step) & \
            (fw[:, 1] > y0 + step) & (fw[:, 1] < y1 - step)
        contact |= near & ~deep
    away = np.ones((H, W), bool)
    away[fy[contact], fx[contact]] = False
    keep = away[y, x]
    assert relative_rmse(ours[y, x][keep], cyc[y, x][keep]) <= 0.04
    assert luminance(ours[fy, fx][contact]).mean() >= luminance(cyc[fy, fx][contact]).mean()
    # A wrong layout (texels of one place compared with another's) would be far off.
    assert relative_rmse(ours[y, x], cyc[y, x][::-1]) > 0.2
    # Box A (x 0.7–1.3, y 0.8–1.4, 0.6 m tall) throws its shadow towards −x on the floor:
    # the profile along x through its middle falls at the same place in both bakes.
    strip = (fw[:, 1] > 0.95) & (fw[:, 1] < 1.25) & (fw[:, 0] < 0.69)
    cx, p_ours = _profile(fw[strip, 0], luminance(ours[fy, fx][strip]), 0.1, 0.69, step)
    _, p_cyc = _profile(fw[strip, 0], luminance(cyc[fy, fx][strip]), 0.1, 0.69, step)
    top, bottom = p_cyc[:3].mean(), p_cyc[-3:].mean()
    assert bottom < 0.7 * top      # there is a shadow to measure
    for frac in (0.25, 0.5, 0.75):
        level = bottom + frac * (top - bottom)
        a, b = _crossing(cx, p_ours, level), _crossing(cx, p_cyc, level)
        assert abs(a - b) <= 2 * step, f"{frac:.0%} level: ours {a:.3f} m, Cycles {b:.3f} m"


def _lit_cube():
    """A welded cube (outward normals, 0.8 m, centred at (1.5, 1.2, 1.0)) in a closed room under
    an area light; returns the cube object."""
    from scenes import room
    room(size=(3.0, 3.0, 2.5), resolution=1)
    specs = ds.closed_box(size=(0.8, 0.8, 0.8), resolution=1)      # inward: flip the winding
    verts = np.concatenate([s.vertices for s in specs])
    faces, off = [], 0
    for s in specs:
        faces.append(s.faces[:, ::-1] + off)
        off += len(s.vertices)
    key = np.round(verts * 1e6).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    cube = demo.mesh_object("Cube", verts[first] + [1.5, 1.2, 1.0],
                            inverse.ravel()[np.concatenate(faces)],
                            demo.new_material("CubeMat", (0.7, 0.7, 0.7)))
    add_light("AREA", (1.3, 1.6, 2.4), size=0.5, energy=200.0)
    return cube


def _user_scene():
    """The demo room plus the user's own UV map on every mesh and an object without material."""
    objects = demo.lightmap_room_scene()
    for o in objects:
        layer = o.data.uv_layers.new(name="UVMap")
        data = np.random.default_rng(len(o.name)).random(len(o.data.loops) * 2).astype(np.float32)
        layer.data.foreach_set("uv", data)
    return objects


def _slots(objects):
    return [(o.name, [(s.link, s.material.name if s.material else None) for s in o.material_slots])
            for o in objects]


def test_bake_and_clear_leave_the_users_uvs_and_materials_byte_identical(fresh_blend):
    objects = _user_scene()
    before, slots, images = blend_hash(), _slots(objects), sorted(i.name for i in bpy.data.images)
    uv_before = {o.name: [l.name for l in o.data.uv_layers] for o in objects}
    report = radiosity_baker.bake(bpy.context.scene, output="LIGHTMAP", material_hookup=True,
                                  lightmap_density=8.0)
    assert len(report.lightmaps) == len(objects)
    for o in objects:
        names = [l.name for l in o.data.uv_layers]
        assert names[:len(uv_before[o.name])] == uv_before[o.name]   # never reordered
        assert names[-1] == UV
        # The display goes through object-level copies: the user's material is untouched.
        shown = o.material_slots[0].material
        assert o.material_slots[0].link == "OBJECT" and shown.get(adapter.TAG)["created"]
        assert any(n.bl_idname == "ShaderNodeTexImage" and n.image.name == f"RB Lightmap {o.name}"
                   for n in shown.node_tree.nodes)
    assert blend_hash() != before
    radiosity_baker.clear(bpy.context.scene)
    assert blend_hash() == before
    assert _slots(objects) == slots
    assert sorted(i.name for i in bpy.data.images) == images
    assert all(m.get(adapter.TAG) is None for m in bpy.data.materials)


def test_a_rebake_reuses_the_lightmap_layer_until_the_mesh_changes(fresh_blend):
    objects = demo.lightmap_room_scene()
    from radiosity_baker.operators.api import _Context, split_options
    radiosity_baker.bake(bpy.context.scene, output="LIGHTMAP", lightmap_density=8.0)
    floor = next(o for o in objects if o.name == "Floor")
    uv_first = np.zeros(len(floor.data.loops) * 2, np.float32)
    floor.data.uv_layers[UV].data.foreach_get("uv", uv_first)

    def sources():
        settings, out = split_options({"lightmap_density": 8.0})
        export = adapter.export_scene(_Context(bpy.context.scene))
        return {g.objects[0][1].name: g.source
                for g in adapter.plan_lightmaps(export, settings, UV, False)}

    assert set(sources().values()) == {"REUSE"}          # xatlas is skipped
    radiosity_baker.bake(bpy.context.scene, output="LIGHTMAP", lightmap_density=8.0)
    uv_again = np.zeros_like(uv_first)
    floor.data.uv_layers[UV].data.foreach_get("uv", uv_again)
    assert np.array_equal(uv_first, uv_again)
    floor.data.vertices[0].co.x -= 0.25                  # the floor changed: unwrap it anew
    floor.data.update()
    got = sources()
    assert got["Floor"] == "XATLAS" and got["Ceiling"] == "REUSE"


def test_the_users_chosen_uv_layer_is_used_and_not_written(fresh_blend):
    objects = demo.lightmap_room_scene()
    floor = next(o for o in objects if o.name == "Floor")
    layer = floor.data.uv_layers.new(name="MyLightmap")
    quad = np.array([[0.05, 0.05], [0.95, 0.05], [0.95, 0.95], [0.05, 0.95]], np.float32)
    layer.data.foreach_set("uv", quad.ravel())
    for o in bpy.context.scene.objects:
        o.select_set(o is floor)
    before = blend_hash()
    report = radiosity_baker.bake(bpy.context.scene, output="LIGHTMAP", lightmap_uv="MyLightmap",
                                  selected_only=True, lightmap_density=16.0)
    got = np.zeros(8, np.float32)
    floor.data.uv_layers["MyLightmap"].data.foreach_get("uv", got)
    assert np.array_equal(got, quad.ravel())
    assert [l.name for l in floor.data.uv_layers] == ["MyLightmap"]
    image = lightmap_oracle.read_image(report.lightmaps[0])
    assert image.shape[0] == image.shape[1] >= 48 and luminance(image).max() > 0
    radiosity_baker.clear(bpy.context.scene)
    assert blend_hash() == before
    assert "MyLightmap" in floor.data.uv_layers


def test_objects_sharing_a_mesh_are_refused_and_nothing_is_written(fresh_blend):
    objects = demo.lightmap_room_scene()
    box = next(o for o in objects if o.name == "BoxA")
    twin = box.copy()                      # a linked duplicate: same mesh data
    twin.location.x += 0.9
    bpy.context.scene.collection.objects.link(twin)
    before = blend_hash()
    with pytest.raises(RadiosityError, match="share mesh"):
        radiosity_baker.bake(bpy.context.scene, output="LIGHTMAP", lightmap_density=8.0)
    assert blend_hash() == before
    assert not [i for i in bpy.data.images if i.get(adapter.TAG)]


def test_an_image_of_the_lightmaps_name_is_refused_and_nothing_is_written(fresh_blend):
    demo.lightmap_room_scene()
    bpy.data.images.new("RB Lightmap Floor", 4, 4).use_fake_user = True
    before = blend_hash()
    with pytest.raises(RadiosityError, match="rename it"):
        radiosity_baker.bake(bpy.context.scene, output="BOTH", lightmap_density=8.0)
    assert blend_hash() == before           # not even the attributes of BOTH
    assert tuple(bpy.data.images["RB Lightmap Floor"].size) == (4, 4)


def test_too_big_a_lightmap_is_refused_before_baking(fresh_blend):
    demo.lightmap_room_scene()
    before = blend_hash()
    with pytest.raises(RadiosityError, match="Lightmap Density"):
        radiosity_baker.bake(bpy.context.scene, output="LIGHTMAP", lightmap_shared=True,
                             lightmap_density=4000.0)
    assert blend_hash() == before


def test_lightmaps_saved_as_exr_beside_the_blend(fresh_blend, tmp_path):
    demo.lightmap_room_scene()
    path = str(tmp_path / "room.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    report = radiosity_baker.bake(bpy.context.scene, output="BOTH", lightmap_shared=True,
                                  lightmap_density=8.0, lightmap_save="EXR")
    image = bpy.data.images[report.lightmaps[0]]
    file = bpy.path.abspath(image.filepath)
    assert os.path.isfile(file) and file.endswith(".exr")
    assert os.path.dirname(file) == str(tmp_path / "lightmaps")
    baked = lightmap_oracle.read_image(image.name)
    image.reload()
    assert np.allclose(lightmap_oracle.read_image(image.name), baked, rtol=1e-6)
    # BOTH also wrote the colour attributes.
    assert all("Radiosity" in bpy.data.objects[n].data.color_attributes
               for n in report.objects)


def test_the_operator_bakes_and_clears_lightmaps(fresh_blend):
    objects = demo.lightmap_room_scene()
    props = bpy.context.scene.radiosity
    props.output = "LIGHTMAP"
    props.lightmap_density = 8.0
    props.material_hookup = True
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    assert all(f"RB Lightmap {o.name}" in bpy.data.images for o in objects)
    assert all(o.material_slots[0].link == "OBJECT" for o in objects)
    assert bpy.ops.radiosity.clear() == {"FINISHED"}
    assert not [i for i in bpy.data.images if i.name.startswith("RB Lightmap")]
    assert all(UV not in o.data.uv_layers and o.material_slots[0].link == "DATA" for o in objects)


def test_a_per_object_density_overrides_the_bakes(fresh_blend):
    objects = demo.lightmap_room_scene()
    box = next(o for o in objects if o.name == "BoxA")
    box["radiosity_lightmap_density"] = 32.0
    report = radiosity_baker.bake(bpy.context.scene, output="LIGHTMAP", lightmap_density=8.0)

    def density(obj):
        """√(texel area / world area) of the object's lightmap UVs at its image's size."""
        w, h = bpy.data.images[f"RB Lightmap {obj.name}"].size
        mesh = obj.data
        uv = np.zeros(len(mesh.loops) * 2, np.float32)
        mesh.uv_layers[UV].data.foreach_get("uv", uv)
        uv = uv.reshape(-1, 2) * [w, h]
        texel_area = world_area = 0.0
        for poly in mesh.polygons:
            idx = list(poly.loop_indices)
            p = uv[idx]
            texel_area += 0.5 * abs(np.dot(p[:, 0], np.roll(p[:, 1], -1)) -
                                    np.dot(p[:, 1], np.roll(p[:, 0], -1)))
            world_area += poly.area
        return np.sqrt(texel_area / world_area)

    # xatlas rounds each chart to whole texels: a 0.6 m side at 8 texels/m becomes 5 texels.
    assert density(box) == pytest.approx(32.0, rel=0.1)
    assert density(next(o for o in objects if o.name == "Floor")) == pytest.approx(8.0, rel=0.1)
    assert density(next(o for o in objects if o.name == "BoxB")) == pytest.approx(8.0, rel=0.25)
    assert report.lightmap_texels > 0


def test_the_cli_bakes_lightmaps(fresh_blend, tmp_path):
    from radiosity_baker import cli
    out = tmp_path / "room.blend"
    assert cli.main(["--demo", "lightmap-room", "-o", str(out), "--target", "lightmap",
                     "--lightmap-density", "8", "--lightmap-shared", "--lightmap-save", "exr"]) == 0
    assert (tmp_path / "lightmaps" / "RB_Lightmap.exr").is_file()
    bpy.ops.wm.open_mainfile(filepath=str(out))
    image = bpy.data.images["RB Lightmap"]
    assert luminance(lightmap_oracle.read_image(image.name)).max() > 0


def test_an_irradiance_lightmap_is_the_light_without_the_surface(fresh_blend):
    """Content 'IRRADIANCE' holds the light arriving: the radiance lightmap divided by each
    surface's reflectance; its display multiplies it with the base colour again."""
    objects = demo.lightmap_room_scene()
    kw = dict(output="LIGHTMAP", lightmap_shared=True, lightmap_density=8.0)
    radiosity_baker.bake(bpy.context.scene, **kw)
    radiance = lightmap_oracle.read_image("RB Lightmap")
    radiosity_baker.bake(bpy.context.scene, lightmap_content="IRRADIANCE", material_hookup=True, **kw)
    light = lightmap_oracle.read_image("RB Lightmap")
    H, W = light.shape[:2]
    for o in objects:
        x, y, _ = lightmap_oracle.texel_world(o, UV, W, H)
        rho = np.array(o.material_slots[0].material.diffuse_color[:3])
        lit = luminance(light[y, x]) > 1e-3
        assert np.allclose(light[y, x][lit] * rho, radiance[y, x][lit], rtol=2e-3, atol=1e-5), o.name
        shown = o.material_slots[0].material
        mul = shown.node_tree.nodes[adapter.NODE_PREFIX + "Lightmap × Albedo"]
        assert mul.operation == "MULTIPLY" and tuple(mul.inputs[1].default_value) == pytest.approx(tuple(rho))


def test_a_lightmap_bake_cancelled_while_lighting_texels_writes_nothing(fresh_blend):
    from radiosity_baker.core.errors import BakeCancelled
    demo.lightmap_room_scene()
    before = blend_hash()
    images = sorted(i.name for i in bpy.data.images)
    seen = []

    def progress(fraction, message):
        seen.append((fraction, message))

    with pytest.raises(BakeCancelled):
        radiosity_baker.bake(bpy.context.scene, output="LIGHTMAP", lightmap_density=8.0,
                             progress=progress,
                             should_cancel=lambda: any("lightmap" in m for _, m in seen))
    assert any(f >= 0.8 and "lightmap" in m for f, m in seen)
    assert blend_hash() == before
    assert sorted(i.name for i in bpy.data.images) == images


def test_half_float_exr_lightmaps_leave_the_scenes_output_settings_alone(fresh_blend, tmp_path):
    demo.lightmap_room_scene()
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "room.blend"))
    out = bpy.context.scene.render.image_settings
    before = (out.file_format, out.color_depth)
    radiosity_baker.bake(bpy.context.scene, output="LIGHTMAP", lightmap_shared=True,
                         lightmap_density=8.0)
    full = lightmap_oracle.read_image("RB Lightmap")
    report = radiosity_baker.bake(bpy.context.scene, output="LIGHTMAP", lightmap_shared=True,
                                  lightmap_density=8.0, lightmap_save="EXR_HALF")
    file = tmp_path / "lightmaps" / "RB_Lightmap.exr"
    assert file.is_file()
    assert (out.file_format, out.color_depth) == before
    half = lightmap_oracle.read_image(report.lightmaps[0])
    lit = full > 1e-2
    assert np.allclose(half[lit], full[lit], rtol=2e-3)     # 16-bit floats, linear
    assert not np.array_equal(half, full)
    # Packed again: the image holds the full-precision texels, not the file's.
    radiosity_baker.bake(bpy.context.scene, output="LIGHTMAP", lightmap_shared=True,
                         lightmap_density=8.0, lightmap_save="PACK")
    image = bpy.data.images["RB Lightmap"]
    assert image.packed_file is not None
    assert np.array_equal(lightmap_oracle.read_image(image.name), full)


def test_a_rendered_lightmapped_cube_shows_no_dark_seams(fresh_blend):
    """A lightmapped cube (every face its own chart) rendered by Cycles through the display
    material (Image Texture, Linear = bilinear): across each of the three edges facing the
    camera, the pixels on the edge are not darker than the darker of the two faces beside it by
    more than 2 %. (Without dilation this fails: the top face's edge shows a dark line at 36 %
    of the faces beside it.)"""
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector
    _lit_cube()
    radiosity_baker.bake(bpy.context.scene, output="LIGHTMAP", lightmap_density=32.0,
                         material_hookup=True)
    scene = bpy.context.scene
    centre = np.array([1.5, 1.2, 1.0])
    view = np.array([1.0, -1.0, 1.0]) / np.sqrt(3.0)
    cam_data = bpy.data.cameras.new("Cam")
    cam_data.type = "ORTHO"
    cam_data.ortho_scale = 1.8
    cam = bpy.data.objects.new("Cam", cam_data)
    cam.location = tuple(centre + 1.1 * view)
    cam.rotation_euler = Vector(tuple(-view)).to_track_quat("-Z", "Y").to_euler()
    scene.collection.objects.link(cam)
    scene.camera = cam
    size = 240
    scene.render.resolution_x = scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    scene.cycles.samples = 16
    scene.cycles.max_bounces = 0
    scene.cycles.use_denoising = False
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.exposure = -1.0
    scene.render.filepath = "//"
    bpy.ops.render.render(write_still=False)
    result = bpy.data.images["Render Result"]
    path = bpy.app.tempdir + "cube_seams.exr"
    scene.render.image_settings.file_format = "OPEN_EXR"
    result.save_render(path, scene=scene)
    img = bpy.data.images.load(path)
    px = np.zeros(size * size * 4, np.float32)
    img.pixels.foreach_get(px)
    lum = luminance(px.reshape(size, size, 4)[..., :3])
    corner = centre + 0.4 * np.array([1.0, -1.0, 1.0])         # the vertex facing the camera
    checked = 0
    for axis in range(3):
        far = corner.copy()
        far[axis] -= 0.8 * np.sign(corner[axis] - centre[axis])
        a = np.array(world_to_camera_view(scene, cam, Vector(corner)))[:2]
        b = np.array(world_to_camera_view(scene, cam, Vector(far)))[:2]
        d = (b - a) / np.linalg.norm(b - a)
        perp = np.array([-d[1], d[0]])
        for t in np.linspace(0.2, 0.8, 13):
            p = (a + t * (b - a)) * size

            def at(q):
                x, y = int(np.floor(q[0])), int(np.floor(q[1]))
                return lum[y, x]

            on = min(at(p + k * perp * 0.5) for k in (-1, 0, 1))
            side = min(at(p + 4 * perp), at(p - 4 * perp))
            assert on >= 0.98 * side, f"edge {axis} at {t:.2f}: {on:.4f} vs {side:.4f}"
            checked += 1
    assert checked == 39


def test_an_unwritable_lightmap_folder_packs_the_lightmap_instead(fresh_blend, tmp_path):
    demo.lightmap_room_scene()
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "room.blend"))
    (tmp_path / "lightmaps").write_text("a file where the folder would go")
    report = radiosity_baker.bake(bpy.context.scene, output="LIGHTMAP", lightmap_shared=True,
                                  lightmap_density=8.0, lightmap_save="EXR")
    image = bpy.data.images[report.lightmaps[0]]
    assert image.packed_file is not None
    assert any("could not be saved" in w for w in report.warnings)
    assert luminance(lightmap_oracle.read_image(image.name)).max() > 0
