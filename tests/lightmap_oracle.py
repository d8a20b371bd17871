"""Cycles as the lightmap oracle: a COMBINED bake into an image on the same UV layer and
resolution as our lightmap, with the anti-aliasing jitter over each texel (box filter, one texel
wide) that our sub-texel samples use too."""
import bpy
import numpy as np

from radiosity_baker.core.lightmap import rasterize
from cycles_oracle import cycles_settings


def bake_image(objects, uv_name, width, height, samples, seed=0):
    """(H, W, 3) float64: Cycles' COMBINED bake of ``objects`` into one image through their
    ``uv_name`` layer (no margin). Leaves materials, active UV maps and selection as they were."""
    scene = bpy.context.scene
    cycles_settings(scene, samples, seed)
    image = bpy.data.images.new("RB_LM_Oracle", width, height, alpha=False, float_buffer=True)
    image.colorspace_settings.name = "Non-Color"
    active = {}
    for o in objects:
        active[o.name] = o.data.uv_layers.active.name if o.data.uv_layers.active else None
        o.data.uv_layers.active = o.data.uv_layers[uv_name]
    mats = {s.material for o in objects for s in o.material_slots if s.material}
    nodes = []
    for m in mats:
        n = m.node_tree.nodes.new("ShaderNodeTexImage")
        n.image = image
        m.node_tree.nodes.active = n
        n.select = True
        nodes.append((m, n))
    for o in scene.objects:
        o.select_set(o in objects)
    bpy.context.view_layer.objects.active = objects[0]
    try:
        result = bpy.ops.object.bake(type="COMBINED", target="IMAGE_TEXTURES", margin=0,
                                     use_clear=True)
        if result != {"FINISHED"}:
            raise RuntimeError(f"Cycles lightmap bake returned {result}")
        px = np.zeros(width * height * 4, np.float32)
        image.pixels.foreach_get(px)
    finally:
        for m, n in nodes:
            m.node_tree.nodes.remove(n)
        for o in objects:
            if active[o.name]:
                o.data.uv_layers.active = o.data.uv_layers[active[o.name]]
        bpy.data.images.remove(image)
    return px.reshape(height, width, 4)[..., :3].astype(np.float64)


def texel_world(obj, uv_name, width, height):
    """Texels whose centre lies on ``obj`` through ``uv_name``: (x (n,), y (n,), world (n, 3))."""
    mesh = obj.data
    mesh.calc_loop_triangles()
    nt = len(mesh.loop_triangles)
    tl = np.zeros(nt * 3, np.int64)
    mesh.loop_triangles.foreach_get("loops", tl)
    tl = tl.reshape(-1, 3)
    uv = np.zeros(len(mesh.loops) * 2, np.float32)
    mesh.uv_layers[uv_name].data.foreach_get("uv", uv)
    uv = uv.reshape(-1, 2).astype(np.float64)[tl] * [width, height]
    vi = np.zeros(len(mesh.loops), np.int64)
    mesh.loops.foreach_get("vertex_index", vi)
    co = np.zeros(len(mesh.vertices) * 3)
    mesh.vertices.foreach_get("co", co)
    m = np.array(obj.matrix_world)
    co = co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]
    tex = rasterize(uv, width, height)
    world = np.einsum("nk,nkj->nj", tex.bary, co[vi[tl]][tex.triangle])
    return tex.x, tex.y, world


def read_image(name):
    """(H, W, 3) float64 pixels of a Blender image."""
    image = bpy.data.images[name]
    w, h = image.size
    px = np.zeros(w * h * 4, np.float32)
    image.pixels.foreach_get(px)
    return px.reshape(h, w, 4)[..., :3].astype(np.float64)
