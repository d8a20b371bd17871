"""Textured albedo: an Image Texture driving the diffuse colour (through colour nodes) gives
every element the texture's mean over its area; a checker floor bleeds like Cycles'."""
import numpy as np

import bpy

import radiosity_baker
from radiosity_baker.core import demo_scenes as ds
from radiosity_baker.core.hierarchy import build_hierarchy
from radiosity_baker.core.scene import Geometry, Materials, Scene
from radiosity_baker.core.textures import AlbedoTexture, element_albedo
from radiosity_baker.operators import adapter, demo

import cycles_oracle
import lightmap_oracle
from conftest import corner_radiance, relative_rmse

RED, WHITE = (0.8, 0.05, 0.05), (0.9, 0.9, 0.9)


def _encode(c):
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def checker_image(n=8, name="Checker"):
    """A byte (sRGB) image: an n × n checker of RED and WHITE (linear values)."""
    img = bpy.data.images.new(name, n, n)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    px = np.where(((i + j) % 2)[..., None] == 1, _encode(RED), _encode(WHITE))
    img.pixels.foreach_set(np.concatenate([px, np.ones((n, n, 1))], axis=2).astype(np.float32).ravel())
    img.update()
    return img


def textured_material(image, build=None, uv_map=None):
    mat = bpy.data.materials.new("Textured")
    if mat.node_tree is None:
        mat.use_nodes = True
    tree = mat.node_tree
    tree.nodes.clear()
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    bsdf = tree.nodes.new("ShaderNodeBsdfDiffuse")
    tex = tree.nodes.new("ShaderNodeTexImage")
    tex.image = image
    tex.interpolation = "Closest"
    tree.links.new(bsdf.outputs[0], out.inputs["Surface"])
    socket = tex.outputs["Color"]
    if build is not None:
        socket = build(tree, socket)
    tree.links.new(socket, bsdf.inputs["Color"])
    if uv_map:
        node = tree.nodes.new("ShaderNodeUVMap")
        node.uv_map = uv_map
        tree.links.new(node.outputs["UV"], tex.inputs["Vector"])
    return mat


def test_element_albedo_is_the_textures_mean_over_the_element():
    # One 2 × 2 m quad in 4 × 4 elements, UVs 0..1: a 2 × 2 image, left half red, right white.
    # Every element lies in one half: it takes that half's colour exactly.
    v = np.array([(0, 0, 0), (2, 0, 0), (2, 2, 0), (0, 2, 0)], np.float64)
    geo = Geometry(v, np.array([[0, 1, 2, 3]]), np.zeros(1, np.int32), np.zeros(1, np.int32),
                   np.array([[0, 1, 2, 3]]), ("Floor",),
                   face_uv=np.array([[(0, 0), (1, 0), (1, 1), (0, 1)]], np.float64))
    px = np.array([[RED, WHITE], [RED, WHITE]], np.float32)
    tex = AlbedoTexture("Half", px, np.ones(3), px.reshape(-1, 3).mean(axis=0).astype(np.float64))
    mats = Materials(("Half",), tex.mean[None], np.array([[1.0, 1.0, 1.0]]), textures=(tex,))
    scene = Scene(geo, mats)
    h = build_hierarchy(scene, 0.5, 1.0)
    rho = element_albedo(h, scene)
    E0 = h.n_elements // 2
    centre = h.receiver_position[h.element_vertices[:E0]].mean(axis=1)
    left = centre[:, 0] < 1.0
    assert left.any() and (~left).any()
    assert np.allclose(rho[left], RED) and np.allclose(rho[~left], WHITE)
    # Receivers on the middle line average both halves; the patches their elements' mean.
    R0 = h.n_receivers // 2
    mid = np.isclose(h.receiver_position[:R0, 0], 1.0)
    assert np.allclose(h.receiver_rho[:R0][mid], 0.5 * (np.array(RED) + np.array(WHITE)))


def test_colour_nodes_between_image_and_shader_are_evaluated(fresh_blend):
    img = checker_image(4, "Small")

    def build(tree, socket):
        mix = tree.nodes.new("ShaderNodeMix")
        mix.data_type = "RGBA"
        mix.blend_type = "MULTIPLY"
        mix.inputs["Factor"].default_value = 1.0
        tree.links.new(socket, mix.inputs[6])
        mix.inputs[7].default_value = (0.5, 1.0, 1.0, 1.0)
        gamma = tree.nodes.new("ShaderNodeGamma")
        gamma.inputs["Gamma"].default_value = 2.0
        tree.links.new(mix.outputs[2], gamma.inputs["Color"])
        return gamma.outputs["Color"]

    rho, _, _, problem, texture = adapter.read_material(textured_material(img, build, "Second"),
                                                        with_texture=True)
    assert problem is None
    tex, uv_map = texture
    assert uv_map == "Second"
    expect_red = (np.array(RED) * [0.5, 1, 1]) ** 2
    expect_white = (np.array(WHITE) * [0.5, 1, 1]) ** 2
    colours = np.unique(np.round(tex.pixels.reshape(-1, 3), 4), axis=0)
    assert len(colours) == 2
    for c in (expect_red, expect_white):
        assert np.abs(colours - c).max(axis=1).min() < 1e-2      # 8-bit sRGB steps
    assert np.allclose(rho, tex.mean, atol=1e-6)
    assert np.allclose(tex.mean, 0.5 * (expect_red + expect_white), atol=1e-2)


def test_unreadable_texture_chain_says_which_node(fresh_blend):
    mat = textured_material(checker_image(4, "Small"))
    mapping = mat.node_tree.nodes.new("ShaderNodeMapping")
    tex = next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeTexImage")
    mat.node_tree.links.new(mapping.outputs[0], tex.inputs["Vector"])
    rho, _, _, problem, texture = adapter.read_material(mat, with_texture=True)
    assert texture is None
    assert "Mapping" in problem and "cannot read" in problem


def checker_floor_room():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    demo.black_world(scene)
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    objects = demo.build_specs(*ds.shadow_room(8, 6))
    floor = next(o for o in objects if o.name == "Floor")
    floor.data.materials.clear()
    # The texture names its UV map: the lightmap oracle bakes with the lightmap UV active.
    floor.data.materials.append(textured_material(checker_image(), uv_map="UVMap"))
    uv = floor.data.uv_layers.new(name="UVMap")
    co = np.array([floor.data.vertices[l.vertex_index].co[:2] for l in floor.data.loops])
    uv.data.foreach_set("uv", (co / 3.0).ravel())
    return objects


def test_checker_floor_bleeds_on_the_walls_like_cycles():
    objects = checker_floor_room()
    export = adapter.export_scene(bpy.context)
    assert export.scene.materials.textures is not None
    assert not export.scene.warnings
    walls = [o for o in objects if o.name not in ("Floor", "Lamp")]
    radiosity_baker.bake(side_output="FRONT")
    mine = np.concatenate([corner_radiance(o) for o in walls])
    a = cycles_oracle.bake_corner_radiance(walls, 128, seed=1)
    b = cycles_oracle.bake_corner_radiance(walls, 128, seed=2)
    a, b = (np.concatenate([x[o.name] for o in walls]) for x in (a, b))
    ref = 0.5 * (a + b)
    err = relative_rmse(mine, ref)
    noise = relative_rmse(a, b) / 2
    assert np.sqrt(max(err ** 2 - noise ** 2, 0.0)) < 0.05, (err, noise)
    # The bleeding itself: the walls' red over green, as in Cycles within 1 %.
    ratio = mine[:, 0].mean() / mine[:, 1].mean()
    assert abs(ratio / (ref[:, 0].mean() / ref[:, 1].mean()) - 1) < 0.01
    assert ratio > 1.1      # the floor's red is on the walls


def test_lightmap_shows_the_checker_sharp_like_cycles():
    # Light × Surface lightmaps multiply each texel's light by the texture over that texel: the
    # floor's lightmap holds the checker where Cycles' Combined bake has it, as bright.
    objects = checker_floor_room()
    floor = next(o for o in objects if o.name == "Floor")
    report = radiosity_baker.bake(bpy.context.scene, output="LIGHTMAP", lightmap_density=16.0)
    image = next(name for name in report.lightmaps if "Floor" in name)
    ours = lightmap_oracle.read_image(image)
    H, W = ours.shape[:2]
    uv = adapter.LIGHTMAP_UV
    x, y, pos = lightmap_oracle.texel_world(floor, uv, W, H)
    cyc = lightmap_oracle.bake_image([floor], uv, W, H, samples=256)
    mine, theirs = ours[y, x], cyc[y, x]
    # Texels well inside a checker cell (a texel straddling an edge mixes both colours, by
    # Cycles' and our sub-texel samples differently), off the boxes standing on the floor
    # (their footprints are dark in Cycles and moved out in ours, see the lightmap docs).
    cell = 3.0 / 8
    fu, fv = (pos[:, 0] / cell) % 1, (pos[:, 1] / cell) % 1
    keep = (fu > 0.2) & (fu < 0.8) & (fv > 0.2) & (fv < 0.8)
    for x0, y0, x1, y1 in [(0.7, 0.8, 1.3, 1.4), (1.8, 1.6, 2.2, 2.3)]:
        keep &= ~((pos[:, 0] > x0 - 0.1) & (pos[:, 0] < x1 + 0.1) & (pos[:, 1] > y0 - 0.1)
                  & (pos[:, 1] < y1 + 0.1))
    red = ((np.floor(pos[:, 0] / cell) + np.floor(pos[:, 1] / cell)) % 2) == 1
    mine, theirs, red = mine[keep], theirs[keep], red[keep]
    assert keep.sum() > 300
    # Sharp: every texel shows its own cell's colour, in ours and (up to noise) in Cycles'.
    assert np.all((mine[:, 1] < 0.3 * mine[:, 0]) == red)
    assert np.mean((theirs[:, 1] < 0.3 * theirs[:, 0]) == red) > 0.95
    # As bright as Cycles' on each colour, in every band (means over the texels of a colour).
    for sel in (red, ~red):
        ratio = mine[sel].mean(axis=0) / theirs[sel].mean(axis=0)
        assert np.all(np.abs(ratio - 1) < 0.08), ratio
