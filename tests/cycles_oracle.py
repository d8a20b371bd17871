"""Cycles as the test oracle: exitant radiance at every face corner of mesh objects.

Cycles' bake to color attributes lands values on the wrong corners in Blender 5.x (see
shared/docs/blender-notes.md; here even triangulated grids correlate only 0.64 with the analytic
falloff of a point light), so the oracle bakes to an *image* instead, on a probe copy of each
object: every triangle of a triangulated copy is cut into three tiny corner triangles (legs 2 % of
its shortest edge) and four that fill the rest. Only the corner triangles get UVs — each its own
5×5-texel cell with its corners a hair outside three texel centres — so only they are baked. The
corner's value is the mean of the 10 texels well inside its corner triangle: the surface averaged
over the first ~1.5 % of the shortest edge from the corner (0.6 % on average) — the limit from
inside the face that Cycles' own colour-attribute bake intends, also on contact lines and in
corners — with 10× the samples of one texel.

The legs are a share of the *shortest* edge, the same length along every edge: as a share of each
edge, a long thin face's corner was averaged far along its long edge — 2 % of a lamp pole's 36 cm
(7 mm), where the light of the shade just above it changes fast: the pole's top corners read 2.8 %
darker than with legs ten times shorter, a luminaire housing's 2–6 %, while square faces (walls,
floors) read the same either way (within 0.05 %).
"""
import math

import bmesh
import bpy
import numpy as np

_UV = "RB_Oracle_UV"
_IMG = "RB_Oracle_Image"
_CELL = 5
_CORNERS = np.array([[0.5, 0.5], [4.5, 0.5], [0.5, 4.5]])
_GROW = 0.005
_CUT = 0.02
#: Texels (i, j) of a cell whose centres lie well inside its corner triangle.
_INSIDE = [(i, j) for i in range(4) for j in range(4) if i + j <= 3]


def _triangulated(blender_object):
    """A triangulated copy of the object's mesh (vertex indices kept)."""
    mesh = blender_object.data.copy()
    bm = bmesh.new()
    bm.from_mesh(mesh)
    bmesh.ops.triangulate(bm, faces=bm.faces)
    bm.to_mesh(mesh)
    bm.free()
    return mesh


def _probe_object(blender_object, tri_mesh):
    """The probe object: each triangle → 3 corner triangles (first) + 4 filling triangles."""
    nv = len(tri_mesh.vertices)
    co = np.zeros(nv * 3)
    tri_mesh.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    nt = len(tri_mesh.polygons)
    tv = np.zeros(nt * 3, np.int64)
    tri_mesh.polygons.foreach_get("vertices", tv)
    tv = tv.reshape(-1, 3)
    mat = np.zeros(nt, np.int64)
    tri_mesh.polygons.foreach_get("material_index", mat)
    a, b, c = co[tv[:, 0]], co[tv[:, 1]], co[tv[:, 2]]
    # Each corner triangle's legs are _CUT of the triangle's shortest edge, along every edge:
    # a long thin face (a lamp's pole, 1.3 × 36 cm) would otherwise average its corner over
    # 2 % of its long edge (7 mm), where the light on it changes fast.
    length = {k: np.linalg.norm(q, axis=1) for k, q in (("ab", b - a), ("bc", c - b),
                                                         ("ca", a - c))}
    short = np.minimum(np.minimum(length["ab"], length["bc"]), length["ca"])

    def cut(edge):
        return (_CUT * short / np.maximum(length[edge], 1e-300))[:, None]

    pts = [a, b, c, a + cut("ab") * (b - a), a + cut("ca") * (c - a), b + cut("bc") * (c - b),
           b + cut("ab") * (a - b), c + cut("ca") * (a - c), c + cut("bc") * (b - c)]
    ids = np.arange(9 * nt).reshape(9, nt)
    A, B, C, AB, AC, BC, BA, CA, CB = ids
    corner_tris = [np.stack([A, AB, AC], 1), np.stack([B, BC, BA], 1), np.stack([C, CA, CB], 1)]
    fill = [np.stack([AB, BA, BC], 1), np.stack([AB, BC, CB], 1), np.stack([AB, CB, CA], 1),
            np.stack([AB, CA, AC], 1)]
    positions = np.concatenate(pts)
    # Weld coincident points (shared edges and vertices), so the probe is watertight.
    key = np.round(positions / 1e-7).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    faces = inverse[np.concatenate(corner_tris + fill)]
    mesh = bpy.data.meshes.new(blender_object.name + "_oracle")
    mesh.from_pydata(positions[first].tolist(), [], faces.tolist())
    for slot in blender_object.material_slots:
        mesh.materials.append(slot.material)
    mesh.polygons.foreach_set("material_index", np.tile(mat, 7).astype(np.int32))
    mesh.update()
    probe = bpy.data.objects.new(blender_object.name + "_oracle", mesh)
    probe.matrix_world = blender_object.matrix_world
    bpy.context.scene.collection.objects.link(probe)
    return probe, nt


def _to_original_corners(original, tri, values):
    """Map per-loop values of the triangulated copy back onto the original mesh's loops.

    Each triangle lies in the original face holding all three of its vertices (bmesh keeps
    vertex indices); a corner of the original face takes the mean of its triangles' corners.
    """
    face_of = {}
    for poly in original.polygons:
        vs = list(poly.vertices)
        for i in range(len(vs)):
            for j in range(i + 1, len(vs)):
                for k in range(j + 1, len(vs)):
                    face_of.setdefault(frozenset((vs[i], vs[j], vs[k])), poly.index)
    corner_loop = {}
    for poly in original.polygons:
        for li in poly.loop_indices:
            corner_loop[(poly.index, original.loops[li].vertex_index)] = li
    sums = np.zeros((len(original.loops), 3))
    counts = np.zeros(len(original.loops))
    for tri_poly in tri.polygons:
        f = face_of[frozenset(tri_poly.vertices)]
        for li in tri_poly.loop_indices:
            target = corner_loop[(f, tri.loops[li].vertex_index)]
            sums[target] += values[li]
            counts[target] += 1
    return sums / np.maximum(counts, 1)[:, None]


def cycles_settings(scene, samples, seed=0, bounces=64):
    """Unbiased Cycles CPU settings for reference bakes: no adaptive sampling (it stops bakes
    early), no denoising, no clamping (Cycles clamps indirect samples at 10 by default, which
    darkens a scene lit by a bright emitter: the Cornell light has radiance 17), deep bounces
    (``bounces=0``: direct light only), and a one-texel box filter for the anti-aliasing
    jitter."""
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.seed = seed
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.use_denoising = False
    scene.cycles.sample_clamp_direct = 0.0
    scene.cycles.sample_clamp_indirect = 0.0
    scene.cycles.max_bounces = bounces
    scene.cycles.diffuse_bounces = bounces
    scene.cycles.pixel_filter_type = "BOX"
    scene.cycles.filter_width = 1.0


def bake_corner_radiance(blender_objects, samples=256, seed=0, bounces=64):
    """Bake COMBINED with Cycles (CPU) and return exitant radiance per vertex.

    Parameters
    ----------
    blender_objects : list of bpy.types.Object (meshes)
    samples : int
        Samples per texel (adaptive sampling off, so every texel gets them all).
    bounces : int
        Cycles' light bounces: 0 bakes the direct light alone.

    Returns
    -------
    dict name → (n_loops, 3) float64: exitant radiance at every face corner (loop) of the
    original mesh — the corner's value from inside its own face (for a quad split into two
    triangles, the mean of the triangles that share the corner).
    """
    scene = bpy.context.scene
    cycles_settings(scene, samples, seed, bounces)
    scene.cycles.filter_width = 0.01  # no sub-texel jitter: sample exactly the texel centre
    scene.render.bake.margin = 0

    tris = [_triangulated(o) for o in blender_objects]
    probes = [_probe_object(o, t) for o, t in zip(blender_objects, tris)]
    copies = [p for p, _ in probes]
    # The originals would shadow their coincident copies: keep them out of the render meanwhile.
    hidden = [(o, o.hide_render) for o in blender_objects]
    for o in blender_objects:
        o.hide_render = True
    n_tris = [3 * n for _, n in probes]     # corner triangles only
    total = sum(n_tris)
    per_row = int(math.ceil(math.sqrt(total)))
    size = per_row * _CELL
    image = bpy.data.images.new(_IMG, size, size, float_buffer=True, alpha=False)
    image.colorspace_settings.name = "Non-Color"

    # Cell corners in UV, grown a little around the cell's triangle centroid.
    centroid = _CORNERS.mean(axis=0)
    local = centroid + (_CORNERS - centroid) * (1 + _GROW)
    start = 0
    lookups = []
    for copy, count in zip(copies, n_tris):
        mesh = copy.data
        cell = start + np.arange(count)
        origin = np.stack([cell % per_row, cell // per_row], axis=1) * _CELL
        loop_start = np.zeros(len(mesh.polygons), np.int64)
        mesh.polygons.foreach_get("loop_start", loop_start)
        loop_start = loop_start[:count]
        uv = np.full((len(mesh.loops), 2), 2.0)   # filling triangles: outside the image
        texel = np.zeros((count, 2), np.int64)
        for k in range(3):
            uv[loop_start + k] = (origin + local[k]) / size
        texel[:] = origin
        layer = mesh.uv_layers.new(name=_UV)
        layer.data.foreach_set("uv", uv.ravel())
        mesh.uv_layers.active = layer
        layer.active_render = True
        lookups.append(texel)
        start += count

    for mat in {slot.material for c in copies for slot in c.material_slots if slot.material}:
        node = mat.node_tree.nodes.new("ShaderNodeTexImage")
        node.image = image
        node.name = "RB_Oracle_Node"
        mat.node_tree.nodes.active = node
        node.select = True

    for obj in scene.objects:
        obj.select_set(False)
    for copy in copies:
        copy.select_set(True)
    bpy.context.view_layer.objects.active = copies[0]
    bpy.context.view_layer.update()
    result = bpy.ops.object.bake(type="COMBINED", target="IMAGE_TEXTURES", margin=0, use_clear=True)
    if result != {"FINISHED"}:
        raise RuntimeError(f"Cycles oracle bake returned {result}")
    pixels = np.zeros(size * size * 4, np.float32)
    image.pixels.foreach_get(pixels)
    pixels = pixels.reshape(size, size, 4)[..., :3].astype(np.float64)

    out = {}
    for obj, tri, (probe, nt), texel in zip(blender_objects, tris, probes, lookups):
        # Corner triangle j·nt + t holds corner j of triangle t of the triangulated copy.
        values = np.mean([pixels[texel[:, 1] + j, texel[:, 0] + i] for i, j in _INSIDE], axis=0)
        values = values.reshape(3, nt, 3).transpose(1, 0, 2)
        loop_start = np.zeros(nt, np.int64)
        tri.polygons.foreach_get("loop_start", loop_start)
        per_loop = np.zeros((len(tri.loops), 3))
        for j in range(3):
            per_loop[loop_start + j] = values[:, j]
        out[obj.name] = _to_original_corners(obj.data, tri, per_loop)
    # Leave the scene as it was.
    for o, flag in hidden:
        o.hide_render = flag
    for mat in {slot.material for c in copies for slot in c.material_slots if slot.material}:
        node = mat.node_tree.nodes.get("RB_Oracle_Node")
        if node:
            mat.node_tree.nodes.remove(node)
    for copy in copies:
        mesh = copy.data
        bpy.data.objects.remove(copy)
        bpy.data.meshes.remove(mesh)
    for tri in tris:
        bpy.data.meshes.remove(tri)
    bpy.data.images.remove(image)
    return out
