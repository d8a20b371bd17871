"""The one adapter between Blender data and the engine: every read and every write is here.

Reading: evaluated meshes (modifiers, instances, world transforms) through the depsgraph, with
``foreach_get`` into numpy; materials from their node trees; lights and world. Writing: the
``Radiosity`` colour attribute, the optional display material hookup and refined copies — each
tagged so that :func:`clear` removes exactly what a bake added and restores what it changed.
"""
import math
from contextlib import contextmanager

import bpy
import numpy as np

from ..core.errors import InvalidGeometryError, RadiosityError
from ..core.glass import Glass
from ..core.textures import AlbedoTexture
from ..core.scene import (AREA, DISK, ELLIPSE, POINT, RECTANGLE, SPOT, SQUARE, SUN, WORLD,
                          Environment, Geometry, Lights, Materials, Scene)

#: Blender 5.x deprecates ``use_nodes`` (node trees are always used); 4.2 still honours it.
_NODES_ALWAYS = bpy.app.version >= (5, 0, 0)


def _uses_nodes(idblock):
    return idblock.node_tree is not None and (_NODES_ALWAYS or getattr(idblock, "use_nodes", False))


#: Custom-property key that tags every datablock and node a bake created or changed.
TAG = "radiosity_baker"
#: Prefix of the nodes the display hookup adds.
NODE_PREFIX = "RB_"
RESULT_COLLECTION = "Radiosity Results"
#: Fallback for materials whose nodes the exporter cannot read: the material's viewport colour
#: (Material › Viewport Display › Color) as diffuse reflectance, no emission. Objects without any
#: material get Cycles' default surface, a diffuse grey of 0.8.
DEFAULT_REFLECTANCE = (0.8, 0.8, 0.8)
#: Most that reflectance + transmittance may reach in a band (the solve needs ρ + τ < 1).
_MAX_ALBEDO = 0.999
_GEOMETRY_TYPES = {"MESH", "CURVE", "SURFACE", "META", "FONT", "CURVES", "POINTCLOUD"}


# --------------------------------------------------------------------------------------------
# Materials
# --------------------------------------------------------------------------------------------

def _socket_color(node, name, notes):
    sock = node.inputs.get(name)
    if sock is None:
        return np.zeros(3)
    if sock.is_linked:
        notes.append(f"'{name}' of {node.name} is driven by nodes (its own value is used)")
    v = sock.default_value
    return np.array([v[0], v[1], v[2]], np.float64)


class _Unreadable(Exception):
    """A colour node chain the exporter cannot evaluate (the message says which node)."""


def _srgb_to_linear(c):
    c = np.asarray(c, np.float32)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


def _image_pixels(image):
    """(H, W, 3) float32 linear pixels of a Blender image (row 0 at v = 0)."""
    w, h = image.size
    if w == 0 or h == 0:
        raise _Unreadable(f"image '{image.name}' has no pixels (missing file?)")
    ch = image.channels
    buf = np.empty(w * h * ch, np.float32)
    image.pixels.foreach_get(buf)
    rgb = buf.reshape(h, w, ch)[..., :3] if ch >= 3 else np.repeat(buf.reshape(h, w, ch)[..., :1], 3, 2)
    space = image.colorspace_settings.name
    if not image.is_float and space in ("sRGB", "Filmic sRGB", "AgX Base sRGB"):
        rgb = _srgb_to_linear(rgb)     # byte images hold encoded values; Cycles decodes them
    elif space not in ("sRGB", "Non-Color", "Linear", "Linear Rec.709", "Linear CIE-XYZ D65",
                       "Raw", "Scene Linear", "scene_linear"):
        raise _Unreadable(f"image '{image.name}' is in colour space '{space}'")
    return np.ascontiguousarray(rgb, np.float32)


def _rgb_to_hsv(c):
    mx, mn = c.max(axis=-1), c.min(axis=-1)
    d = mx - mn
    s = np.where(mx > 0, d / np.where(mx > 0, mx, 1), 0.0)
    safe = np.where(d > 0, d, 1)
    r, g, b = c[..., 0], c[..., 1], c[..., 2]
    h = np.where(mx == r, (g - b) / safe, np.where(mx == g, 2 + (b - r) / safe, 4 + (r - g) / safe))
    h = np.where(d > 0, (h / 6.0) % 1.0, 0.0)
    return h, s, mx


def _hsv_to_rgb(h, s, v):
    i = np.floor(h * 6.0) % 6
    f = h * 6.0 - np.floor(h * 6.0)
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    choices = [np.stack(x, -1) for x in ((v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q))]
    out = choices[0]
    for k in range(1, 6):
        out = np.where((i == k)[..., None], choices[k], out)
    return out


def _blend(kind, fac, a, b):
    """Blender's colour mix ``kind`` of ``a`` and ``b`` at factor ``fac``."""
    if kind == "MIX":
        mixed = b
    elif kind == "MULTIPLY":
        mixed = a * b
    elif kind == "ADD":
        mixed = a + b
    elif kind == "SUBTRACT":
        mixed = a - b
    elif kind == "SCREEN":
        mixed = 1 - (1 - a) * (1 - b)
    elif kind == "DARKEN":
        mixed = np.minimum(a, b)
    elif kind == "LIGHTEN":
        mixed = np.maximum(a, b)
    else:
        raise _Unreadable(f"mix mode '{kind}'")
    return (1 - fac) * a + fac * mixed


def _color_value(sock, found, depth=0):
    """A colour input's value: (3,) where constant, (H, W, 3) where an Image Texture drives it
    through colour nodes (Mix, Hue/Saturation, Brightness/Contrast, Gamma, Invert, RGB). The
    image's name and UV map go into ``found`` (one image per material)."""
    if not sock.is_linked:
        v = sock.default_value
        return np.array([v[0], v[1], v[2]], np.float64) if hasattr(v, "__len__") else \
            np.full(3, float(v))
    if depth > 32:
        raise _Unreadable("a node chain too deep")
    link = sock.links[0]
    node, out = link.from_node, link.from_socket
    kind = node.bl_idname
    inp = node.inputs

    def val(name, d=depth + 1):
        return _color_value(inp[name], found, d)

    def scalar(name):
        s = inp[name]
        if s.is_linked:
            raise _Unreadable(f"'{name}' of node '{node.name}' is driven by nodes")
        return float(s.default_value)

    if kind == "NodeReroute":
        return _color_value(inp[0], found, depth + 1)
    if kind == "ShaderNodeRGB":
        v = out.default_value
        return np.array(v[:3], np.float64)
    if kind == "ShaderNodeTexImage":
        if out.name != "Color":
            raise _Unreadable(f"the '{out.name}' output of image node '{node.name}'")
        if node.image is None:
            raise _Unreadable(f"image node '{node.name}' has no image")
        vec = inp["Vector"]
        uv_map = ""
        if vec.is_linked:
            src = vec.links[0].from_node
            if src.bl_idname == "ShaderNodeUVMap":
                uv_map = src.uv_map
            elif not (src.bl_idname == "ShaderNodeTexCoord" and vec.links[0].from_socket.name == "UV"):
                raise _Unreadable(f"image node '{node.name}' reads its coordinates from "
                                  f"'{src.name}' (only UV maps are read)")
        if found and (found[0] != node.image.name or found[1] != uv_map):
            raise _Unreadable("more than one image")
        found[:] = [node.image.name, uv_map]
        return _image_pixels(node.image)
    if kind == "ShaderNodeMix":
        if node.data_type != "RGBA":
            raise _Unreadable(f"mix node '{node.name}' of type {node.data_type}")
        fac = scalar("Factor")
        a = _color_value(inp[6], found, depth + 1)
        b = _color_value(inp[7], found, depth + 1)
        res = _blend(node.blend_type, min(max(fac, 0.0), 1.0) if node.clamp_factor else fac, a, b)
        return np.clip(res, 0, 1) if node.clamp_result else res
    if kind == "ShaderNodeMixRGB":
        res = _blend(node.blend_type, scalar("Fac"), val("Color1"), val("Color2"))
        return np.clip(res, 0, 1) if node.use_clamp else res
    if kind == "ShaderNodeGamma":
        g = scalar("Gamma")
        c = val("Color")
        return np.where(c > 0, np.maximum(c, 0) ** g, c)
    if kind == "ShaderNodeBrightContrast":
        bright, contrast = scalar("Bright"), scalar("Contrast")
        return np.maximum((1 + contrast) * val("Color") + bright - contrast * 0.5, 0.0)
    if kind == "ShaderNodeInvert":
        f = scalar("Fac")
        c = val("Color")
        return (1 - f) * c + f * (1 - c)
    if kind == "ShaderNodeHueSaturation":
        hue, sat, value, fac = scalar("Hue"), scalar("Saturation"), scalar("Value"), scalar("Fac")
        c = np.asarray(val("Color"), np.float64)
        h, s_, v = _rgb_to_hsv(c)
        adj = _hsv_to_rgb((h + hue + 0.5) % 1.0, np.clip(s_ * sat, 0, 1), v * value)
        return np.maximum((1 - fac) * c + fac * adj, 0.0)
    raise _Unreadable(f"node '{node.name}' ({node.bl_label})")


def _textured_color(node, name, notes, textures, scale):
    """A shader's colour input, textures included: its mean colour (3,); where an image drives
    it, (pixels, image name, UV map, scale) goes into ``textures``."""
    sock = node.inputs.get(name)
    if sock is None:
        return np.zeros(3)
    if not sock.is_linked:
        return _socket_color(node, name, notes)
    found = []
    try:
        value = _color_value(sock, found)
    except _Unreadable as why:
        notes.append(f"'{name}' of {node.name} is driven by {why}, which the bake cannot read "
                     "(its own value is used)")
        return _socket_color(node, name, notes)
    value = np.asarray(value, np.float64)
    if value.ndim == 1:
        return value
    mean = value.reshape(-1, 3).mean(axis=0)
    textures.append((value.astype(np.float32), found[0], found[1], np.asarray(scale, np.float64)))
    return mean


def _socket_float(node, name, notes, default=0.0):
    sock = node.inputs.get(name)
    if sock is None:
        return default
    if sock.is_linked:
        notes.append(f"'{name}' of {node.name} is driven by nodes (its own value is used)")
    return float(sock.default_value)


def _read_shader(node, notes, depth=0, textures=None, scale=1.0):
    """(reflectance, emission, transmittance, ok) of the shader tree rooted at ``node``.

    Colours are (3,) float64 (a textured reflectance: its mean). ``ok`` is False where the tree
    holds a shader the bake cannot read. Images driving a diffuse colour go into ``textures`` as
    (pixels, image name, UV map, weight): their share of the reflectance is ``weight ×`` image.
    """
    zero = np.zeros(3)
    textures = [] if textures is None else textures
    if node is None or depth > 16:
        return zero, zero, zero, node is None
    kind = node.bl_idname
    if kind == "NodeReroute":
        link = node.inputs[0].links[0] if node.inputs[0].is_linked else None
        return _read_shader(link.from_node if link else None, notes, depth + 1, textures, scale)
    if kind == "ShaderNodeBsdfPrincipled":
        # Its transmission lobe is specular (glass), not diffuse: it takes light away from the
        # diffuse reflection and is not baked as translucency.
        metallic = _socket_float(node, "Metallic", notes)
        transmission = _socket_float(node, "Transmission Weight", notes)
        k = (1 - metallic) * (1 - transmission)
        base = _textured_color(node, "Base Color", notes, textures, np.asarray(scale) * k)
        rho = base * k
        strength = _socket_float(node, "Emission Strength", notes)
        emission = _socket_color(node, "Emission Color", notes) * strength
        return rho, emission, zero, True
    if kind == "ShaderNodeBsdfDiffuse":
        return _textured_color(node, "Color", notes, textures, scale), zero, zero, True
    if kind == "ShaderNodeBsdfTranslucent":
        return zero, zero, _socket_color(node, "Color", notes), True
    if kind == "ShaderNodeEmission":
        return zero, _socket_color(node, "Color", notes) * _socket_float(node, "Strength", notes), zero, True
    if kind in ("ShaderNodeMixShader", "ShaderNodeAddShader"):
        shaders = [s for s in node.inputs if s.type == "SHADER"]
        if kind == "ShaderNodeAddShader":
            weights = (1.0, 1.0)
        else:
            fac = min(max(_socket_float(node, "Fac", notes, 0.5), 0.0), 1.0)
            weights = (1 - fac, fac)
        parts = [_read_shader(s.links[0].from_node if s.is_linked else None, notes, depth + 1,
                              textures, np.asarray(scale) * w) for s, w in zip(shaders, weights)]
        colours = tuple(weights[0] * parts[0][i] + weights[1] * parts[1][i] for i in range(3))
        return (*colours, parts[0][3] and parts[1][3])
    return zero, zero, zero, False


def _active_output(tree):
    outs = [n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial"]
    for n in outs:
        if n.is_active_output and n.target in ("ALL", "CYCLES"):
            return n
    for n in outs:
        if n.target in ("ALL", "CYCLES"):
            return n
    return outs[0] if outs else None


def _user_output(material):
    """The material output Cycles renders the user's own shading with: the active one, but
    behind a bake's display hookup (an active ``RB_Output``) the output it replaced — a baked
    file baked again must see the user's materials, not their last bake shown as emission."""
    tree = material.node_tree
    out = _active_output(tree)
    if out is None or not out.name.startswith(NODE_PREFIX):
        return out
    previous = tree.nodes.get(dict(material.get(TAG, {})).get("previous_output", ""))
    if previous is not None and not previous.name.startswith(NODE_PREFIX):
        return previous
    others = [n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial"
              and not n.name.startswith(NODE_PREFIX) and n.target in ("ALL", "CYCLES")]
    return others[0] if others else None


#: Principled BSDFs at least this transmissive are panes of glass, not diffuse surfaces.
_GLASS_TRANSMISSION = 0.5


def _closed(faces):
    """Whether faces (f, 4) (-1 pads triangles) are a closed surface: every edge in two faces
    (a pane modelled as a box, not a sheet)."""
    edges = []
    for f in faces:
        ring = [int(x) for x in f if x >= 0]
        edges += [tuple(sorted((ring[i], ring[(i + 1) % len(ring)]))) for i in range(len(ring))]
    if not edges:
        return False
    _, counts = np.unique(np.array(edges), axis=0, return_counts=True)
    return bool((counts == 2).all())


def glass_of(material):
    """(colour (3,), IOR) when ``material`` is clear glass — a Glass BSDF, or a Principled BSDF
    with Transmission ≥ 0.5 (and not metallic) — at its surface output; else None."""
    if material is None or material.node_tree is None:
        return None
    out = _user_output(material)
    if out is None or not out.inputs["Surface"].is_linked:
        return None
    node = out.inputs["Surface"].links[0].from_node
    notes = []
    if node.bl_idname == "ShaderNodeBsdfGlass":
        return _socket_color(node, "Color", notes), _socket_float(node, "IOR", notes, 1.5)
    if node.bl_idname == "ShaderNodeBsdfPrincipled":
        if (_socket_float(node, "Transmission Weight", notes) >= _GLASS_TRANSMISSION
                and _socket_float(node, "Metallic", notes) < 0.5):
            return _socket_color(node, "Base Color", notes), _socket_float(node, "IOR", notes, 1.5)
    return None


def _is_display_material(material):
    """A material a bake created only to show its result (nothing of the user's)."""
    return material is not None and bool(dict(material.get(TAG, {})).get("created"))


def user_materials(blender_object, evaluated):
    """The materials of ``blender_object``'s slots as the user set them: a lightmap hookup's
    object-level display copies give way to the materials they replaced, and a display
    material a bake added to a material-less object counts as no material."""
    slots = [s.material for s in evaluated.material_slots]
    saved = dict(blender_object.get(TAG, {})).get("lightmap_slots")
    if saved is not None and len(saved) == len(slots):
        data = list(blender_object.data.materials) if blender_object.data is not None else []
        for i, rec in enumerate(saved):
            if rec["link"] == "OBJECT":
                slots[i] = bpy.data.materials.get(rec["object_material"]) \
                    if rec["object_material"] else None
            else:
                slots[i] = data[i] if i < len(data) else None
    return [None if _is_display_material(m) else m for m in slots]


def read_material(material, with_texture=False):
    """Reflectance, emitted radiance and diffuse transmittance of a Blender material.

    With ``with_texture`` a fifth value: (AlbedoTexture, UV map name or "" for the default) when
    an image drives the diffuse colour (``reflectance`` is then the surface's mean), else None.

    Returns
    -------
    reflectance : (3,) float64, emission : (3,) float64, transmittance : (3,) float64,
    problem : str or None
        ``problem`` says why the material could not be read exactly (None when it could).
        Reflectance and transmittance are kept non-negative with ``reflectance + transmittance``
        below 1 in every band (scaled down to 0.999 where a band reaches 1; ``problem`` says so).
    """
    out = _read_material(material)
    return out if with_texture else out[:4]


def _read_material(material):
    """:func:`read_material` with its texture always returned."""
    zero = np.zeros(3)
    if material is None:
        return np.array(DEFAULT_REFLECTANCE), zero, zero, None, None
    fallback = np.array(material.diffuse_color[:3], np.float64)
    tree = material.node_tree
    if tree is None:  # Blender 4.2 with use_nodes off: Cycles shows the viewport colour
        return fallback, zero, zero, None, None
    out = _user_output(material)
    if out is None or not out.inputs["Surface"].is_linked:
        return zero, zero, zero, None, None   # no surface: black in Cycles
    notes = []
    textures = []
    rho, emission, tau, ok = _read_shader(out.inputs["Surface"].links[0].from_node, notes,
                                          textures=textures)
    if not ok:
        return fallback, zero, zero, ("uses shader nodes the bake cannot read; its viewport "
                                      "display colour is used as diffuse reflectance"), None
    texture = None
    if textures:
        pixels, image, uv_map, weight = textures[0]
        if len({(t[1], t[2]) for t in textures}) > 1:
            notes.append(f"has several textures: only image '{image}' varies over the surface "
                         "(the others are baked by their mean)")
        texture = (AlbedoTexture(image, pixels, weight, pixels.reshape(-1, 3).mean(axis=0)
                                 .astype(np.float64)), uv_map)
    rho, tau = np.maximum(rho, 0.0), np.maximum(tau, 0.0)
    total = rho + tau
    over = total >= 1
    if over.any():
        # A surface cannot scatter more than it receives.
        scale = np.where(over, _MAX_ALBEDO / np.where(over, total, 1.0), 1.0)
        rho, tau = rho * scale, tau * scale
        if tau.any():
            notes.append("reflectance + transmittance ≥ 1: both scaled down to 0.999 in total")
        else:
            notes.append("reflectance ≥ 1 clamped to 0.999")
    problem = "; ".join(dict.fromkeys(notes)) or None
    # Emission keeps its sign: a negative strength is refused by the scene's validation,
    # naming the material, not silently baked as none.
    return rho, emission, tau, problem, texture


# --------------------------------------------------------------------------------------------
# Meshes and lights
# --------------------------------------------------------------------------------------------

def _alive(blender_object):
    """Whether ``blender_object`` and its data still exist (not deleted since it was read)."""
    try:
        data = blender_object.data
        if data is not None:
            data.name
        return True
    except ReferenceError:
        return False


def _rendered_objects(view_layer):
    """Pointers of the objects Cycles renders in ``view_layer``: in a collection that is not
    excluded from it nor disabled in renders (camera icon), and not disabled in renders
    themselves. Hidden in the viewport or not — a ceiling hidden to look into a room still
    closes it in the render, so it closes it in the bake."""
    out = set()

    def walk(layer_collection):
        if layer_collection.exclude or layer_collection.collection.hide_render:
            return
        out.update(o.as_pointer() for o in layer_collection.collection.objects
                   if not o.hide_render)
        for child in layer_collection.children:
            walk(child)

    walk(view_layer.layer_collection)
    return out


@contextmanager
def _shown_in_viewport(scene, view_layer, rendered):
    """Objects and collections hidden in the viewport (eye or monitor icon) but rendered are
    shown while the block runs, so that the depsgraph evaluates them (it leaves hidden objects
    out), and hidden again after it, exactly as they were. Yields how many were hidden."""
    hidden_eye = [o for o in scene.objects if not o.hide_render and o.hide_get(view_layer=view_layer)]
    hidden_obj = [o for o in scene.objects if not o.hide_render and o.hide_viewport]
    hidden_col = [c for c in scene.collection.children_recursive
                  if c.hide_viewport and not c.hide_render]
    layers = []

    def walk(lc):
        for child in lc.children:
            if not child.exclude and not child.collection.hide_render:
                if child.hide_viewport:
                    layers.append(child)
                walk(child)

    walk(view_layer.layer_collection)
    n_hidden = sum(1 for o in scene.objects
                   if o.as_pointer() in rendered and not o.visible_get(view_layer=view_layer))
    selected = {o.as_pointer() for o in hidden_eye if o.select_get(view_layer=view_layer)}
    try:
        for c in hidden_col:
            c.hide_viewport = False
        for lc in layers:
            lc.hide_viewport = False
        for o in hidden_obj:
            o.hide_viewport = False
        for o in hidden_eye:
            o.hide_set(False, view_layer=view_layer)
        yield n_hidden
    finally:
        for o in hidden_eye:
            o.hide_set(True, view_layer=view_layer)
            o.select_set(o.as_pointer() in selected, view_layer=view_layer)
        for o in hidden_obj:
            o.hide_viewport = True
        for lc in layers:
            lc.hide_viewport = True
        for c in hidden_col:
            c.hide_viewport = True


def _mesh_arrays(mesh, matrix):
    """World-space polygons of an evaluated mesh: quads and triangles kept, n-gons triangulated.

    Returns vertices (v, 3), faces (f, 4) with −1 pads, loops (f, 4), material index (f,).
    """
    return _placed(_mesh_local(mesh), matrix)


def _mesh_local(mesh):
    """(vertices (v, 3) in the mesh's own space, faces (f, 4), loops (f, 4), material index
    (f,)) of an evaluated mesh: what every instance of it shares."""
    nv = len(mesh.vertices)
    co = np.empty(nv * 3, np.float64)
    mesh.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    npoly = len(mesh.polygons)
    if npoly == 0:
        return co, np.zeros((0, 4), np.int64), np.zeros((0, 4), np.int64), np.zeros(0, np.int32)
    loop_start = np.empty(npoly, np.int64)
    loop_total = np.empty(npoly, np.int64)
    mat_index = np.empty(npoly, np.int32)
    mesh.polygons.foreach_get("loop_start", loop_start)
    mesh.polygons.foreach_get("loop_total", loop_total)
    mesh.polygons.foreach_get("material_index", mat_index)
    loop_vert = np.empty(len(mesh.loops), np.int64)
    mesh.loops.foreach_get("vertex_index", loop_vert)

    small = loop_total <= 4
    idx = np.flatnonzero(small)
    corner = np.arange(4)[None, :]
    valid = corner < loop_total[idx, None]
    loops = np.where(valid, loop_start[idx, None] + corner, -1)
    faces_small = np.where(valid, loop_vert[np.maximum(loops, 0)], -1)
    out_faces, out_loops, out_mat = [faces_small], [loops], [mat_index[idx]]
    if (~small).any():
        mesh.calc_loop_triangles()
        nt = len(mesh.loop_triangles)
        tri_loops = np.empty(nt * 3, np.int64)
        tri_poly = np.empty(nt, np.int64)
        mesh.loop_triangles.foreach_get("loops", tri_loops)
        mesh.loop_triangles.foreach_get("polygon_index", tri_poly)
        tri_loops = tri_loops.reshape(-1, 3)
        big = ~small[tri_poly]
        tl = tri_loops[big]
        pad = -np.ones((len(tl), 1), np.int64)
        out_loops.append(np.concatenate([tl, pad], axis=1))
        out_faces.append(np.concatenate([loop_vert[tl], pad], axis=1))
        out_mat.append(mat_index[tri_poly[big]])
    return co, np.concatenate(out_faces), np.concatenate(out_loops), np.concatenate(out_mat)


def _placed(local, matrix, uv=None):
    """:func:`_mesh_local` arrays moved into the world by ``matrix`` (4, 4): vertices
    transformed, the winding restored under a mirroring transform (with the face UVs ``uv``
    (f, 4, 2), if given: then they are returned fifth)."""
    co, faces, loops, mats = local
    m = np.array(matrix, np.float64)
    world = co @ m[:3, :3].T + m[:3, 3]
    with np.errstate(invalid="ignore"):  # a NaN transform is refused by name in validation
        mirrored = np.linalg.det(m[:3, :3]) < 0
    if mirrored:  # a mirroring transform flips the winding: restore it
        faces = faces.copy()
        loops = loops.copy()
        quad = faces[:, 3] >= 0
        faces[quad] = faces[quad][:, [0, 3, 2, 1]]
        loops[quad] = loops[quad][:, [0, 3, 2, 1]]
        faces[~quad, :3] = faces[~quad][:, [0, 2, 1]]
        loops[~quad, :3] = loops[~quad][:, [0, 2, 1]]
        if uv is not None:
            uv = uv.copy()
            uv[quad] = uv[quad][:, [0, 3, 2, 1]]
            uv[~quad, :3] = uv[~quad][:, [0, 2, 1]]
    if uv is not None:
        return world, faces, loops, mats, uv
    return world, faces, loops, mats


def _custom_light_nodes(light):
    """Whether a light's node tree does more than the default Emission (colour 1, strength 1)."""
    for node in light.node_tree.nodes:
        if node.bl_idname == "ShaderNodeOutputLight":
            continue
        if node.bl_idname != "ShaderNodeEmission":
            return True
        c, s = node.inputs["Color"], node.inputs["Strength"]
        if c.is_linked or s.is_linked or tuple(c.default_value[:3]) != (1.0, 1.0, 1.0) or s.default_value != 1.0:
            return True
    return False


def _light_record(blender_object, matrix, warnings):
    light = blender_object.data
    m = np.array(matrix, np.float64)
    power = np.array(light.color[:3], np.float64) * float(light.energy)
    if getattr(light, "use_temperature", False):
        power = power * np.array(light.temperature_color[:3], np.float64)
    power = power * 2.0 ** float(getattr(light, "exposure", 0.0))
    axis_u, axis_v, axis_w = m[:3, 0], m[:3, 1], m[:3, 2]
    direction = -axis_w / max(np.linalg.norm(axis_w), 1e-300)
    rec = dict(names=blender_object.name, kind=POINT, position=m[:3, 3], direction=direction,
               axis_u=axis_u, axis_v=axis_v, power=power, radius=0.0, spot_size=0.0,
               spot_blend=0.0, shape=SQUARE, size_u=0.0, size_v=0.0, soft_falloff=0.0)
    normalized = getattr(light, "normalize", True)
    if light.type in ("POINT", "SPOT"):
        rec["kind"] = POINT if light.type == "POINT" else SPOT
        rec["radius"] = float(light.shadow_soft_size)
        rec["soft_falloff"] = float(getattr(light, "use_soft_falloff", False))
        if not normalized:
            rec["power"] = power * 4.0       # unnormalized: intensity Φ/π instead of Φ/(4π)
        if light.type == "SPOT":
            rec["spot_size"] = float(light.spot_size)
            rec["spot_blend"] = float(light.spot_blend)
            if getattr(light, "use_square", False):
                warnings.append(f"Light '{blender_object.name}': square spots are baked as round")
    elif light.type == "SUN":
        rec["kind"] = SUN
        rec["radius"] = float(light.angle)
        if not normalized and light.angle > 0:
            rec["power"] = power * math.pi * math.sin(light.angle / 2) ** 2
    elif light.type == "AREA":
        rec["kind"] = AREA
        shape = {"SQUARE": SQUARE, "RECTANGLE": RECTANGLE, "DISK": DISK, "ELLIPSE": ELLIPSE}[light.shape]
        rec["shape"] = shape
        rec["size_u"] = float(light.size)
        rec["size_v"] = float(light.size_y if shape in (RECTANGLE, ELLIPSE) else light.size)
        if not normalized:
            area = rec["size_u"] * rec["size_v"] * np.linalg.norm(axis_u) * np.linalg.norm(axis_v)
            rec["power"] = power * area * (math.pi / 4 if shape in (DISK, ELLIPSE) else 1.0)
        if getattr(getattr(light, "cycles", None), "is_portal", False):
            # A portal emits nothing: it marks an opening the world's light comes through.
            rec["portal"] = 1.0
            rec["power"] = np.zeros(3)
        elif light.spread < math.pi - 1e-6:
            warnings.append(f"Light '{blender_object.name}': spread below 180° is baked as 180°")
        rec["axis_u"] = axis_u
        rec["axis_v"] = axis_v
    if _uses_nodes(light) and _custom_light_nodes(light):
        warnings.append(f"Light '{blender_object.name}': light nodes are ignored (colour × power used)")
    return rec


#: Equirectangular size of a World rendered by Cycles (a background its nodes do not give
#: directly: a Sky Texture, a Mapping node, mixes), and its samples per pixel.
WORLD_PROBE_SIZE = (256, 128)
WORLD_PROBE_SAMPLES = 16


def _render_world(world):
    """The World's background as an equirectangular radiance map (H, W, 3) float32, rendered
    by Cycles in a temporary scene with a panoramic camera oriented so that its image uses
    Cycles' own environment mapping (see :class:`core.scene.Environment`); the user's scenes
    are not touched (a *Render Result* image the file already had shows this render after)."""
    import math
    import os
    import tempfile
    W, H = WORLD_PROBE_SIZE
    probe = bpy.data.scenes.new("RB World Probe")
    cam_data = bpy.data.cameras.new("RB World Probe")
    cam = bpy.data.objects.new("RB World Probe", cam_data)
    path = os.path.join(tempfile.mkdtemp(prefix="rb_world_"), "world.exr")
    image = None
    had_result = any(i.type == "RENDER_RESULT" for i in bpy.data.images)
    try:
        probe.world = world
        probe.render.engine = "CYCLES"
        probe.cycles.device = "CPU"
        probe.cycles.samples = WORLD_PROBE_SAMPLES
        probe.cycles.use_adaptive_sampling = False
        probe.cycles.use_denoising = False
        probe.cycles.pixel_filter_type = "BOX"
        probe.cycles.filter_width = 1.0
        probe.render.resolution_x, probe.render.resolution_y = W, H
        probe.render.resolution_percentage = 100
        probe.render.image_settings.file_format = "OPEN_EXR"
        probe.render.image_settings.color_depth = "32"
        probe.render.filepath = path
        cam_data.type = "PANO"
        cam_data.panorama_type = "EQUIRECTANGULAR"
        cam.rotation_euler = (math.pi / 2, 0.0, -math.pi / 2)
        probe.collection.objects.link(cam)
        probe.camera = cam
        bpy.ops.render.render(write_still=True, scene=probe.name)
        image = bpy.data.images.load(path)
        px = np.empty(W * H * image.channels, np.float32)
        image.pixels.foreach_get(px)
        return px.reshape(H, W, image.channels)[..., :3].copy()
    finally:
        if image is not None:
            bpy.data.images.remove(image)
        if not had_result:   # the render made Blender's "Render Result" image: not ours to keep
            for img in [i for i in bpy.data.images if i.type == "RENDER_RESULT"]:
                bpy.data.images.remove(img)
        bpy.data.objects.remove(cam)
        bpy.data.cameras.remove(cam_data)
        bpy.data.scenes.remove(probe)
        try:
            os.remove(path)
            os.rmdir(os.path.dirname(path))
        except OSError:
            pass


def _world_record(scene):
    """(light records or None, warning or None, Environment or None) for the scene's World.

    A uniform background — the world colour without nodes, or a Background shader with unlinked
    Colour and Strength — becomes a WORLD light of radiance colour × strength. An equirectangular
    Environment Texture on the Background's Colour (default coordinates) becomes an
    :class:`Environment` and three WORLD lights, one per band, of power strength. Any other
    background (a Sky Texture, a Mapping node, mixes) is rendered by Cycles into such a map
    (:func:`_render_world`), so it is what Cycles would show.
    """
    world = scene.world
    if world is None:
        return None, None, None
    radiance = np.array(world.color[:3], np.float64)
    tree = world.node_tree if _uses_nodes(world) else None
    if tree is not None:
        outs = [n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputWorld"]
        out = next((n for n in outs if n.is_active_output), outs[0] if outs else None)
        if out is None or not out.inputs["Surface"].is_linked:
            return None, None, None
        node = out.inputs["Surface"].links[0].from_node
        c = node.inputs.get("Color") if node.bl_idname == "ShaderNodeBackground" else None
        st = node.inputs.get("Strength") if c is not None else None
        env = c.links[0].from_node if c is not None and c.is_linked else None
        if (env is not None and env.bl_idname == "ShaderNodeTexEnvironment" and not st.is_linked
                and env.projection == "EQUIRECTANGULAR" and env.image is not None
                and not env.inputs["Vector"].is_linked):
            try:
                pixels = _image_pixels(env.image)
            except _Unreadable as why:
                return None, (f"World '{world.name}': {why}; the world's light is left out"), None
            strength = float(st.default_value)
            recs = [dict(names=f"World '{world.name}' ({band})", kind=WORLD,
                         power=strength * np.eye(3)[k], band=float(k + 1), shape=SQUARE)
                    for k, band in enumerate(("red", "green", "blue"))]
            return recs, None, Environment(env.image.name, pixels)
        if c is None or c.is_linked or st.is_linked:
            # A Sky Texture, a Mapping node, a mix...: Cycles renders the background for us.
            try:
                pixels = _render_world(world)
            except RuntimeError as why:
                return None, (f"World '{world.name}': its background could not be rendered "
                              f"({why}); the world's light is left out"), None
            if not np.isfinite(pixels).all():
                return None, (f"World '{world.name}': its background renders non-finite "
                              "values; the world's light is left out"), None
            if not (pixels > 0).any():
                return None, None, None
            recs = [dict(names=f"World '{world.name}' ({band})", kind=WORLD,
                         power=np.eye(3)[k], band=float(k + 1), shape=SQUARE)
                    for k, band in enumerate(("red", "green", "blue"))]
            return recs, None, Environment(f"{world.name} (rendered)", pixels)
        radiance = np.array(c.default_value[:3], np.float64) * float(st.default_value)
    if not (radiance > 0).any():
        return None, None, None
    if not np.isfinite(radiance).all():
        return None, (f"World '{world.name}' has a non-finite colour or strength; it is left "
                      "out"), None
    return [dict(names=f"World '{world.name}'", kind=WORLD, power=radiance, shape=SQUARE)], None, None


class Export:
    """What :func:`export_scene` read: the core scene plus the Blender objects behind it.

    Attributes
    ----------
    scene : core Scene
    targets : list of (object_index, bpy.types.Object) — objects whose results can be written
        (real mesh objects whose evaluated topology matches their mesh)
    """

    def __init__(self, scene, targets, object_refs):
        self.scene = scene
        self.targets = targets
        self.object_refs = object_refs

    def drop_removed(self, groups=()):
        """Forget the targets (and lightmap groups' members) whose Blender object or mesh was
        deleted since the export — by a script or a timer while a modal bake ran: writing to
        them raised ``ReferenceError`` and left the job stuck. Returns their names."""
        names = self.scene.geometry.object_names
        gone = [names[k] for k, obj in self.targets if not _alive(obj)]
        if gone:
            self.targets = [(k, obj) for k, obj in self.targets if _alive(obj)]
            self.object_refs = [o if o is not None and _alive(o) else None
                                for o in self.object_refs]
        for g in groups:
            g.objects = [(k, obj) for k, obj in g.objects if _alive(obj)]
        return gone


def export_scene(context, selected_only=False):
    """Read the evaluated scene into core arrays.

    Every rendered geometry object (:func:`_rendered_objects`), hidden in the viewport or not,
    is evaluated through the depsgraph (modifiers, instanced collections, world transforms) and
    takes part in the lighting; lights likewise.
    With ``selected_only`` only the selected objects receive results (the targets).
    """
    rendered = _rendered_objects(context.view_layer)
    with _shown_in_viewport(context.scene, context.view_layer, rendered) as n_hidden:
        return _export_scene(context, selected_only, rendered, n_hidden)


def _export_scene(context, selected_only, rendered, n_hidden):
    scene = context.scene
    view_layer = context.view_layer
    depsgraph = context.evaluated_depsgraph_get()  # a bpy.types.Context or api._Context
    warnings = []
    if n_hidden:
        warnings.append(f"{n_hidden} object(s) hidden in the viewport were baked, as they "
                        "render: the bake follows render visibility (the camera icon)")
    mat_index = {}
    mat_rows = []
    problems = {}

    glass_rows = {}            # material row → (colour, IOR) of clear glass

    def material_row(material):
        key = material.name if material is not None else None
        if key not in mat_index:
            rho, emission, tau, problem, texture = read_material(material, with_texture=True)
            mat_index[key] = len(mat_rows)
            mat_rows.append((key or "(no material)", rho, emission, tau, texture))
            glass = glass_of(material)
            if glass is not None:
                glass_rows[mat_index[key]] = glass
            elif problem:
                problems[key] = problem
        return mat_index[key]

    def face_uvs(mesh, obj_name, rows, f_mat, loops):
        """(f, 4, 2) UVs of the faces whose material is textured, in its texture's UV map."""
        out = None
        for m in np.unique(rows):
            texture = mat_rows[m][4]
            if texture is None:
                continue
            uv_name = texture[1]
            layer = mesh.uv_layers.get(uv_name) if uv_name else next(
                (l for l in mesh.uv_layers if l.active_render), None)
            if layer is None:
                warnings.append(f"Object '{obj_name}' has no UV map "
                                f"{repr(uv_name) if uv_name else '(none at all)'} for the texture "
                                f"of material '{mat_rows[m][0]}': baked by the texture's mean")
                continue
            uv = np.empty(len(mesh.loops) * 2, np.float64)
            layer.data.foreach_get("uv", uv)
            uv = uv.reshape(-1, 2)
            if out is None:
                out = np.zeros((len(f_mat), 4, 2))
            sel = f_mat == m
            out[sel] = uv[np.maximum(loops[sel], 0)]
        return out

    verts, faces, fobj, fmat, floops, fuv = [], [], [], [], [], []
    glass_tris, glass_colour, glass_ior, glass_sheet, glass_names = [], [], [], [], set()
    any_uv = False
    names, refs, targets = [], [], []
    light_recs = []
    prototypes = {}
    offset = 0
    for inst in depsgraph.object_instances:
        obj = inst.object
        original = (inst.instance_object.original if inst.is_instance else obj.original)
        owner = inst.parent.original if inst.is_instance and inst.parent else original
        if original.hide_render or owner.as_pointer() not in rendered:
            continue
        if obj.type == "LIGHT":
            light_recs.append(_light_record(original, inst.matrix_world, warnings))
            continue
        if obj.type not in _GEOMETRY_TYPES:
            continue
        # Instances of one evaluated mesh (a collection instanced 200 times, geometry-nodes
        # instances) read it once: each instance only places the shared arrays.
        key = obj.data.as_pointer() if inst.is_instance and obj.type == "MESH" else None
        name = original.name if not inst.is_instance else f"{owner.name}/{original.name}"
        if key is not None and key in prototypes:
            local, f_mat, uvs = prototypes[key]
        else:
            try:
                mesh = obj.to_mesh()
            except RuntimeError:
                mesh = None
            if mesh is None:
                continue
            try:
                local = _mesh_local(mesh)
                slots = user_materials(original, obj)
                rows = np.array([material_row(s) for s in slots] or [material_row(None)], np.int32)
                f_mat = rows[np.clip(local[3], 0, len(rows) - 1)]
                uvs = face_uvs(mesh, name, rows, f_mat, local[2])
            finally:
                obj.to_mesh_clear()
            if key is not None:
                prototypes[key] = (local, f_mat, uvs)
        if uvs is not None:
            v, f, loops, mi, uvs = _placed(local, inst.matrix_world, uvs)
        else:
            v, f, loops, mi = _placed(local, inst.matrix_world)
        if glass_rows:
            # Panes of glass leave the geometry: light passes them (core.glass).
            pane = np.isin(f_mat, list(glass_rows)) if len(f) else np.zeros(0, bool)
            if pane.any():
                sheet = not _closed(f[pane])
                for row in np.flatnonzero(pane):
                    tri = [(0, 1, 2)] if f[row, 3] < 0 else [(0, 1, 2), (0, 2, 3)]
                    for a, b, c in tri:
                        glass_tris.append(v[f[row, [a, b, c]]])
                        colour, ior = glass_rows[int(f_mat[row])]
                        glass_colour.append(colour)
                        glass_ior.append(ior)
                        glass_sheet.append(sheet)
                glass_names.add(name)
                keep = ~pane
                f, loops, f_mat = f[keep], loops[keep], f_mat[keep]
                if uvs is not None:
                    uvs = uvs[keep]
        if len(f) == 0:
            continue
        k = len(names)
        names.append(name)
        refs.append(original)
        fmat.append(f_mat)
        fuv.append(uvs if uvs is not None else np.zeros((len(f), 4, 2)))
        any_uv = any_uv or uvs is not None
        verts.append(v)
        faces.append(np.where(f >= 0, f + offset, -1))
        fobj.append(np.full(len(f), k, np.int32))
        floops.append(loops)
        offset += len(v)
        wanted = not selected_only or original.select_get(view_layer=view_layer)
        if (wanted and not inst.is_instance and original.type == "MESH"
                and len(original.data.loops) == len(mesh_loops_of(original, depsgraph))):
            targets.append((k, original))
        elif wanted and not inst.is_instance and original.type == "MESH":
            warnings.append(f"Object '{original.name}': its modifiers change its topology, so its "
                            "result can only be written to a refined copy (it still takes part "
                            "in the lighting)")

    if problems:
        for key, why in problems.items():
            warnings.append(f"Material '{key}' {why}")
    world_lights, world_note, environment = _world_record(scene)
    if world_note:
        warnings.append(world_note)
    if world_lights is not None:
        light_recs += world_lights
    elif any(r.get("portal") for r in light_recs):
        warnings.append("Portal lights do nothing without world light (a world colour or "
                        "strength above 0)")
    if not verts:
        raise InvalidGeometryError(
            "Nothing to bake: no visible, render-enabled mesh object with faces in the scene")
    if selected_only and not targets:
        raise InvalidGeometryError("Nothing to bake: no visible, render-enabled mesh object is "
                                   "selected (or 'Selected only' is on)")
    geometry = Geometry(np.concatenate(verts), np.concatenate(faces), np.concatenate(fobj),
                        np.concatenate(fmat), np.concatenate(floops), tuple(names),
                        np.concatenate(fuv) if any_uv else None)
    textures = tuple(r[4][0] if r[4] is not None else None for r in mat_rows)
    materials = Materials(tuple(r[0] for r in mat_rows), np.array([r[1] for r in mat_rows]),
                          np.array([r[2] for r in mat_rows]), np.array([r[3] for r in mat_rows]),
                          textures if any(t is not None for t in textures) else None)
    lights = Lights.concat(light_recs)
    glass = None
    if glass_tris:
        glass = Glass(np.array(glass_tris, np.float64), np.array(glass_colour, np.float64),
                      np.array(glass_ior, np.float64), np.array(glass_sheet, bool),
                      tuple(sorted(glass_names)))
    return Export(Scene(geometry, materials, lights, tuple(warnings), environment, glass),
                  targets, refs)


def mesh_loops_of(blender_object, depsgraph):
    """Loops of the evaluated mesh (to compare topology with the original mesh)."""
    evaluated = blender_object.evaluated_get(depsgraph)
    return evaluated.data.loops if evaluated.type == "MESH" else []


# --------------------------------------------------------------------------------------------
# Write-back
# --------------------------------------------------------------------------------------------

def _name_taken(mesh, name):
    return name in mesh.attributes or name in mesh.uv_layers


def _our_attributes(tag):
    """Every attribute name bakes wrote to a mesh (files from before the list: the one)."""
    tag = dict(tag or {})
    names = list(tag.get("attributes", []))
    if tag.get("attribute") and tag["attribute"] not in names:
        names.append(tag["attribute"])
    return names


def _ours(mesh, name):
    return name in _our_attributes(mesh.get(TAG))


def check_writable(export, attribute_name, refined_copy):
    """Refuse before anything is written if a target's name clash would overwrite user data."""
    if refined_copy:
        return
    for _, obj in export.targets:
        mesh = obj.data
        if mesh.library is not None:
            raise RadiosityError(f"Object '{obj.name}': its mesh '{mesh.name}' is linked from a "
                                 "library and cannot be written; make it local or use 'Refined copy'")
        if _name_taken(mesh, attribute_name) and not _ours(mesh, attribute_name):
            raise RadiosityError(
                f"Object '{obj.name}': mesh '{mesh.name}' already has an attribute or UV map named "
                f"'{attribute_name}' that Radiosity Baker did not create; rename it or choose "
                "another output name. Nothing was baked")


def _corner_colors(result, k, n_loops):
    """RGBA per loop of object k from the result's per-corner radiance."""
    geo = result.scene.geometry
    sel = np.flatnonzero(geo.face_object == k)
    loops = geo.face_loops[sel]
    rad = result.corner_radiance[sel]
    rgba = np.zeros((n_loops, 4), np.float32)
    rgba[:, 3] = 1.0
    ok = loops >= 0
    rgba[loops[ok], :3] = rad[ok]
    return rgba


def write_attributes(export, result, attribute_name):
    """Write the per-corner result as a FLOAT_COLOR attribute on every target mesh.

    Returns the names of the objects written and notes for the report.
    """
    written, notes = [], []
    meshes_done = {}
    for k, obj in export.targets:
        mesh = obj.data
        if mesh.name in meshes_done:
            notes.append(f"Object '{obj.name}' shares mesh '{mesh.name}' with "
                         f"'{meshes_done[mesh.name]}': the attribute shows that object's light")
            continue
        rgba = _corner_colors(result, k, len(mesh.loops))
        tag = dict(mesh.get(TAG, {}))
        attrs = mesh.color_attributes
        if "previous_active" not in tag:
            tag["previous_active"] = attrs.active_color_name or ""
            render = attrs.render_color_index
            tag["previous_render"] = (attrs[render].name if 0 <= render < len(attrs) else "")
        attr = attrs.get(attribute_name)
        if attr is not None and (attr.domain != "CORNER" or attr.data_type != "FLOAT_COLOR"):
            attrs.remove(attr)
            attr = None
        if attr is None:
            attr = attrs.new(attribute_name, "FLOAT_COLOR", "CORNER")
        attr.data.foreach_set("color", rgba.ravel())
        attrs.active_color = attr
        attrs.render_color_index = [a.name for a in attrs].index(attr.name)
        tag["attribute"] = attribute_name
        tag["attributes"] = list(dict.fromkeys(_our_attributes(tag) + [attribute_name]))
        mesh[TAG] = tag
        mesh.update()
        meshes_done[mesh.name] = obj.name
        written.append(obj.name)
    return written, notes


def attribute_snapshot(export, attribute_name):
    """What :func:`write_attributes` with ``attribute_name`` would change on the targets' meshes
    (the attribute's data, the active and render colour attributes, the bake's tag), so that
    :func:`restore_attributes` can put it back exactly — for a live preview that is cancelled.
    """
    snap = {}
    for _, obj in export.targets:
        mesh = obj.data
        if mesh.name in snap:
            continue
        attrs = mesh.color_attributes
        attr = attrs.get(attribute_name)
        data = None
        if attr is not None:
            n = len(attr.data)
            values = np.zeros(n * 4, np.float32)
            if attr.data_type in ("FLOAT_COLOR", "BYTE_COLOR"):
                attr.data.foreach_get("color", values)
            data = (attr.domain, attr.data_type, values)
        tag = mesh.get(TAG)
        render = attrs.render_color_index
        snap[mesh.name] = dict(mesh=mesh, data=data,
                               tag=None if tag is None else tag.to_dict(),
                               active=attrs.active_color_name or "",
                               default=attrs.default_color_name or "",
                               render=attrs[render].name if 0 <= render < len(attrs) else "")
    return snap


def other_attribute_named(export, attribute_name):
    """Whether a target mesh has a non-colour attribute called ``attribute_name`` (which
    :func:`write_attributes` would leave alone and shadow with 'name.001')."""
    return any(attribute_name in obj.data.attributes
               and attribute_name not in obj.data.color_attributes
               for _, obj in export.targets)


def restore_attributes(snapshot, attribute_name):
    """Undo :func:`write_attributes` on the meshes of an :func:`attribute_snapshot`."""
    for item in snapshot.values():
        mesh = item["mesh"]
        try:
            attrs = mesh.color_attributes
        except ReferenceError:        # the mesh was deleted during the bake: nothing to undo
            continue
        attr = attrs.get(attribute_name)
        data = item["data"]
        if data is None:
            if attr is not None:
                attrs.remove(attr)
        else:
            domain, data_type, values = data
            if attr is None or attr.domain != domain or attr.data_type != data_type:
                if attr is not None:
                    attrs.remove(attr)
                attr = attrs.new(attribute_name, data_type, domain)
            attr.data.foreach_set("color", values)
        # By name, unconditionally: Blender 5 keeps a removed attribute's name as the active
        # one, and a re-created attribute moves to the end of the list.
        attrs.active_color_name = item["active"]
        attrs.default_color_name = item["default"]
        names = [a.name for a in attrs]
        if item["render"] in names:
            attrs.render_color_index = names.index(item["render"])
        if item["tag"] is None:
            if TAG in mesh:
                del mesh[TAG]
        else:
            mesh[TAG] = item["tag"]
        mesh.update()


def write_refined_copies(export, result, attribute_name, context):
    """New mesh objects at element resolution, in a 'Radiosity Results' collection."""
    h = result.hierarchy
    geo = result.scene.geometry
    coll = bpy.data.collections.get(RESULT_COLLECTION)
    if coll is None:
        coll = bpy.data.collections.new(RESULT_COLLECTION)
        coll[TAG] = {"created": True}
        context.scene.collection.children.link(coll)
    E0 = h.n_elements // 2
    written = []
    for k, name in enumerate(geo.object_names):
        faces = np.flatnonzero(geo.face_object == k)
        if len(faces) == 0:
            continue
        elems, elem_face = [], []
        for f in faces:
            pieces, fl = result.hierarchy_faces(f)
            ids = np.concatenate([np.arange(h.face_elements[g], h.face_elements[g + 1])
                                  for g in pieces] + [np.zeros(0, np.int64)])
            elems.append(ids + (E0 if bool(result.face_side[f]) != fl else 0))
            elem_face.append(np.full(len(ids), f))
        elems = np.concatenate(elems)
        elem_face = np.concatenate(elem_face)
        # Boundary loops with T-vertices (conforming: no cracks where elements of different
        # levels meet); side-1 elements use the side-1 twins of the same receivers.
        side0 = elems % E0
        loop_recv, loop_total = h.element_outline(side0)
        flip = np.repeat(elems >= E0, loop_total)
        R0 = h.n_receivers // 2
        loop_recv = np.where(flip, loop_recv + R0, loop_recv)
        loop_start = np.concatenate([[0], np.cumsum(loop_total)[:-1]])
        if flip.any():  # back side: reverse each loop so the copy faces the shown side
            order = np.arange(len(loop_recv))
            for e in np.flatnonzero(elems >= E0):
                a, b = loop_start[e], loop_start[e] + loop_total[e]
                order[a + 1:b] = order[a + 1:b][::-1]
            loop_recv = loop_recv[order]
        used, loop_vertex = np.unique(loop_recv, return_inverse=True)
        positions = h.receiver_position[used]
        mesh = bpy.data.meshes.new(f"{name}_radiosity")
        mesh.vertices.add(len(positions))
        mesh.vertices.foreach_set("co", positions.ravel())
        mesh.loops.add(len(loop_vertex))
        mesh.loops.foreach_set("vertex_index", loop_vertex)
        mesh.polygons.add(len(elems))
        mesh.polygons.foreach_set("loop_start", loop_start)
        # Materials: reuse the source object's materials when it is a real object.
        source = export.object_refs[k]
        mat_of_face = np.zeros(len(elems), np.int32)
        if source is not None and source.type == "MESH" and source.material_slots:
            for slot in source.material_slots:
                mesh.materials.append(slot.material)
            slot_names = [s.material.name if s.material else "(no material)" for s in source.material_slots]
            face_mat = geo.face_material[elem_face]
            names_of = np.array(result.scene.materials.names, dtype=object)[face_mat]
            lookup = {n: i for i, n in enumerate(slot_names)}
            mat_of_face = np.array([lookup.get(n, 0) for n in names_of], np.int32)
        mesh.polygons.foreach_set("material_index", mat_of_face)
        mesh.update(calc_edges=True)
        mesh.validate(verbose=False)
        rgba = np.zeros((len(loop_vertex), 4), np.float32)
        rgba[:, 3] = 1
        rgba[:, :3] = result.solution.receiver_radiance[loop_recv]
        attr = mesh.color_attributes.new(attribute_name, "FLOAT_COLOR", "CORNER")
        attr.data.foreach_set("color", rgba.ravel())
        mesh.color_attributes.active_color = attr
        mesh[TAG] = {"attribute": attribute_name, "created": True}
        obj = bpy.data.objects.new(f"{name}_radiosity", mesh)
        obj[TAG] = {"created": True, "source": name}
        coll.objects.link(obj)
        written.append(obj.name)
    return written


def hook_materials(objects, attribute_name):
    """Add Attribute → Emission → (new, active) Material Output to the objects' materials.

    The original output stays in the tree, inactive; :func:`clear` removes the added nodes and
    makes it active again. Objects without a material get a display material the bake creates.
    """
    done = set()
    for obj in objects:
        if not obj.material_slots:
            mat = bpy.data.materials.get("RB Radiosity Display") or bpy.data.materials.new("RB Radiosity Display")
            mat[TAG] = {"created": True}
            obj.data.materials.append(mat)
            obj.data[TAG] = dict(obj.data.get(TAG, {}), added_material=mat.name)
        for slot in obj.material_slots:
            mat = slot.material
            if mat is None or mat.name in done or mat.library is not None:
                continue
            done.add(mat.name)
            if mat.node_tree is None:   # Blender 4.2 material without nodes
                mat.use_nodes = True
            tree = mat.node_tree
            if any(n.name.startswith(NODE_PREFIX) for n in tree.nodes):
                shown = tree.nodes.get(NODE_PREFIX + "Attribute")
                if shown is not None:      # hooked by an earlier bake: show this one's name
                    shown.attribute_name = attribute_name
                continue
            previous = _active_output(tree)
            attr = tree.nodes.new("ShaderNodeAttribute")
            attr.name = attr.label = NODE_PREFIX + "Attribute"
            attr.attribute_name = attribute_name
            emit = tree.nodes.new("ShaderNodeEmission")
            emit.name = emit.label = NODE_PREFIX + "Emission"
            out = tree.nodes.new("ShaderNodeOutputMaterial")
            out.name = out.label = NODE_PREFIX + "Output"
            out.target = "ALL"
            x = (previous.location.x if previous else 300) + 250
            attr.location = (x, 300)
            emit.location = (x + 200, 300)
            out.location = (x + 400, 300)
            tree.links.new(attr.outputs["Color"], emit.inputs["Color"])
            tree.links.new(emit.outputs["Emission"], out.inputs["Surface"])
            out.is_active_output = True
            tag = dict(mat.get(TAG, {}))
            tag["previous_output"] = previous.name if previous else ""
            mat[TAG] = tag
    return sorted(done)


def _pop_material(mesh, index):
    """Remove a mesh's material slot, and the objects' slot with it: ``materials.pop`` leaves
    every object using the mesh one empty slot too many (Blender 5), ``clear`` does not."""
    if len(mesh.materials) == 1:
        mesh.materials.clear()
    else:
        mesh.materials.pop(index=index)


def clear(scene):
    """Remove everything bakes added to objects of ``scene``; restore what they changed.

    Returns the number of datablocks cleaned.
    """
    cleaned = clear_lightmaps(scene)
    coll = bpy.data.collections.get(RESULT_COLLECTION)
    for obj in list(scene.objects):
        if TAG in obj and obj[TAG].get("created"):
            mesh = obj.data
            bpy.data.objects.remove(obj)
            if mesh is not None and mesh.users == 0:
                bpy.data.meshes.remove(mesh)
            cleaned += 1
    if coll is not None and TAG in coll and not coll.objects:
        bpy.data.collections.remove(coll)
    for obj in scene.objects:
        if obj.type != "MESH":
            continue
        mesh = obj.data
        tag = mesh.get(TAG)
        if tag is None:
            continue
        tag = dict(tag)
        attrs = mesh.color_attributes
        for name in _our_attributes(tag):   # every name a bake wrote, not only the last
            if name in attrs:
                attrs.remove(attrs[name])
        # By name, and to nothing where there was nothing: Blender 5 keeps a removed
        # attribute's name as the active one.
        prev = tag.get("previous_active", "")
        attrs.active_color_name = prev if prev in attrs else ""
        prev_render = tag.get("previous_render", "")
        attrs.default_color_name = prev_render if prev_render in attrs else ""
        if prev_render and prev_render in attrs:
            attrs.render_color_index = [a.name for a in attrs].index(prev_render)
        added = tag.get("added_material")
        if added:
            idx = [m.name if m else None for m in mesh.materials].index(added) \
                if added in [m.name if m else None for m in mesh.materials] else -1
            if idx >= 0:
                _pop_material(mesh, idx)
        del mesh[TAG]
        cleaned += 1
    for mat in list(bpy.data.materials):
        tag = mat.get(TAG)
        if tag is None:
            continue
        if tag.get("created"):
            if mat.users == 0:
                bpy.data.materials.remove(mat)
            continue
        tree = mat.node_tree
        if tree is not None:
            for n in [n for n in tree.nodes if n.name.startswith(NODE_PREFIX)]:
                tree.nodes.remove(n)
            prev = tree.nodes.get(tag.get("previous_output", ""))
            if prev is not None:
                prev.is_active_output = True
        del mat[TAG]
        cleaned += 1
    return cleaned


# --------------------------------------------------------------------------------------------
# Lightmaps
# --------------------------------------------------------------------------------------------

#: The lightmap UV layer a bake creates unless the user names one of theirs.
LIGHTMAP_UV = "RadiosityLightmap"
#: Blender's limit on UV maps per mesh.
_MAX_UV_LAYERS = 8
#: Folder beside the .blend that saved lightmaps go to.
LIGHTMAP_FOLDER = "lightmaps"


class LightmapGroup:
    """Objects baked into one atlas image, and where its UVs come from.

    Attributes
    ----------
    objects : list of (object_index, bpy.types.Object)
    image_name : str
    source : "XATLAS" (unwrap now), "REUSE" (our layer is current) or "USER" (the user's layer)
    key : str — hash of the group's geometry and lightmap settings (for reuse on re-bake)
    width, height : int — known for REUSE and USER
    """

    def __init__(self, objects, image_name, source, key, width=0, height=0):
        self.objects = objects
        self.image_name = image_name
        self.source = source
        self.key = key
        self.width = width
        self.height = height


def _object_density(obj, settings):
    """Texels per metre for one object: its 'radiosity_lightmap_density' custom property
    (a per-object resolution override), else the bake's."""
    value = obj.get("radiosity_lightmap_density")
    try:
        value = float(value) if value is not None else 0.0
    except (TypeError, ValueError):
        value = 0.0
    return value if value > 0 else settings.lightmap_density


def _group_key(scene, members, settings):
    """A hash of what the lightmap layout depends on: the members' world triangles, densities,
    padding and size limit."""
    import hashlib

    geo = scene.geometry
    corners = geo.corners()
    digest = hashlib.sha1()
    digest.update(repr((settings.lightmap_padding, settings.lightmap_max_size)).encode())
    for k, obj in members:
        faces = np.flatnonzero(geo.face_object == k)
        digest.update(obj.name.encode())
        digest.update(repr(_object_density(obj, settings)).encode())
        digest.update(np.ascontiguousarray(geo.faces[faces] - geo.faces[faces].min(initial=0)).tobytes())
        digest.update(np.ascontiguousarray(geo.face_loops[faces]).tobytes())
        digest.update(np.ascontiguousarray(corners[faces], np.float32).tobytes())
    return digest.hexdigest()


def plan_lightmaps(export, settings, uv_name, shared):
    """Check the targets can take a lightmap and decide each group's UV source — before
    anything is baked or written.

    Raises RadiosityError naming the object when a lightmap cannot be written: a mesh shared by
    several objects, a linked mesh, a name clash with an attribute, no room for another UV map.
    """
    by_mesh = {}
    for _, obj in export.targets:
        mesh = obj.data
        if mesh.library is not None:
            raise RadiosityError(f"Object '{obj.name}': its mesh '{mesh.name}' is linked from a "
                                 "library and cannot take a lightmap; make it local")
        if mesh.name in by_mesh:
            raise RadiosityError(
                f"Objects '{by_mesh[mesh.name]}' and '{obj.name}' share mesh '{mesh.name}': a "
                "lightmap needs its own UVs per object; make them single user (Object › "
                "Relations › Make Single User) or bake only one of them")
        by_mesh[mesh.name] = obj.name
        layer = mesh.uv_layers.get(uv_name)
        if layer is None:
            if uv_name in mesh.attributes:
                raise RadiosityError(
                    f"Object '{obj.name}': mesh '{mesh.name}' has an attribute named "
                    f"'{uv_name}'; choose another lightmap UV map name. Nothing was baked")
            if len(mesh.uv_layers) >= _MAX_UV_LAYERS:
                raise RadiosityError(
                    f"Object '{obj.name}': mesh '{mesh.name}' already has {_MAX_UV_LAYERS} UV "
                    "maps, the most Blender allows; remove one or name one of them as the "
                    "lightmap UV map. Nothing was baked")
    geo = export.scene.geometry
    _, areas = geo.face_normals_and_areas()
    area_of = np.bincount(geo.face_object, areas, minlength=len(geo.object_names))
    need = [(obj, area_of[k] * _object_density(obj, settings) ** 2) for k, obj in export.targets]
    pools = [need] if shared else [[n] for n in need]
    for pool in pools:
        side = np.sqrt(sum(t for _, t in pool))
        if side > settings.lightmap_max_size:
            who = (f"Object '{pool[0][0].name}'" if len(pool) == 1
                   else f"The {len(pool)} objects' shared lightmap")
            raise RadiosityError(
                f"{who} needs a lightmap of at least {side:.0f} texels on a side at "
                f"{settings.lightmap_density:g} texels/m (at most {settings.lightmap_max_size}); "
                "lower the Lightmap Density, or bake objects into separate lightmaps. Nothing "
                "was baked")
    if shared:
        parts = [("RB Lightmap", list(export.targets))]
    else:
        parts = [(f"RB Lightmap {obj.name}", [(k, obj)]) for k, obj in export.targets]
    groups = []
    for image_name, members in parts:
        image = bpy.data.images.get(image_name)
        if image is not None and image.get(TAG) is None:
            raise RadiosityError(f"An image named '{image_name}' exists that Radiosity Baker did "
                                 "not create; rename it. Nothing was baked")
        key = _group_key(export.scene, members, settings)
        sources = set()
        width = height = 0
        for _, obj in members:
            mesh = obj.data
            tag = mesh.get(TAG, {})
            lm = dict(tag.get("lightmap", {})) if tag else {}
            if uv_name in mesh.uv_layers and lm.get("uv") != uv_name:
                sources.add("USER")
            elif uv_name in mesh.uv_layers and lm.get("key") == key:
                sources.add("REUSE")
                width, height = int(lm.get("width", 0)), int(lm.get("height", 0))
            else:
                sources.add("XATLAS")
        if "USER" in sources and len(sources) > 1:
            names = ", ".join(f"'{o.name}'" for _, o in members)
            raise RadiosityError(f"Objects {names} share one lightmap, but only some have a UV "
                                 f"map named '{uv_name}'; give all of them one or none")
        source = "USER" if "USER" in sources else ("XATLAS" if "XATLAS" in sources else "REUSE")
        groups.append(LightmapGroup(members, image_name, source, key, width, height))
    return groups


def _loop_uvs(mesh, uv_name):
    layer = mesh.uv_layers[uv_name]
    uv = np.zeros(len(mesh.loops) * 2, np.float32)
    layer.data.foreach_get("uv", uv)
    return uv.reshape(-1, 2).astype(np.float64)


def lightmap_targets(export, result, groups, settings, uv_name):
    """One core LightmapTarget per group: xatlas UVs, or the layer's (ours or the user's).

    In steps (xatlas runs on a worker thread: a dense mesh unwraps for seconds); returns
    (targets, notes).
    """
    from ..core.lightmap import LightmapTarget, face_triangles, unwrap_objects
    from ..core.steps import in_background

    geo = result.scene.geometry
    corners = geo.corners()
    targets, notes = [], []
    for g in groups:
        ks = [k for k, _ in g.objects]
        if g.source == "XATLAS":
            scale = [_object_density(o, settings) / settings.lightmap_density for _, o in g.objects]
            target, _ = yield from in_background(unwrap_objects, geo, ks, settings, scale,
                                                 message="lightmap: unwrapping with xatlas")
            g.width, g.height = target.width, target.height
            targets.append(target)
            continue
        faces_l, corner_l, uv_l, area_w, area_uv = [], [], [], 0.0, 0.0
        for k, obj in g.objects:
            face, corner = face_triangles(geo, np.flatnonzero(geo.face_object == k))
            loops = geo.face_loops[face[:, None], corner]
            uv = _loop_uvs(obj.data, uv_name)[loops]                        # (T, 3, 2)
            faces_l.append(face)
            corner_l.append(corner)
            uv_l.append(uv)
            w = corners[face[:, None], corner]
            area_w += 0.5 * np.linalg.norm(np.cross(w[:, 1] - w[:, 0], w[:, 2] - w[:, 0]), axis=1).sum() \
                * (_object_density(obj, settings) / settings.lightmap_density) ** 2
            e1, e2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
            area_uv += 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum()
            outside = int(((uv < 0) | (uv > 1)).any(axis=(1, 2)).sum())
            if outside:
                notes.append(f"Object '{obj.name}': {outside} triangle(s) of UV map '{uv_name}' "
                             "lie outside the 0–1 square and get no lightmap texels")
        if g.source == "USER" or not (g.width and g.height):
            # The user's layout at the requested density: side² · uv area = world area · density².
            side = settings.lightmap_density * np.sqrt(area_w / max(area_uv, 1e-12))
            side = int(min(max(16, 2 ** int(np.ceil(np.log2(max(side, 16))))), settings.lightmap_max_size))
            g.width = g.height = side
        targets.append(LightmapTarget(np.concatenate(faces_l), np.concatenate(corner_l),
                                      np.concatenate(uv_l), g.width, g.height))
    return targets, notes


def _write_uv_layer(mesh, uv_name, loops, uv):
    layer = mesh.uv_layers.get(uv_name)
    if layer is None:
        layer = mesh.uv_layers.new(name=uv_name, do_init=False)
        if layer is None or layer.name != uv_name:
            raise RadiosityError(f"Mesh '{mesh.name}': could not add UV map '{uv_name}'")
    data = np.zeros((len(mesh.loops), 2), np.float32)
    ok = loops >= 0
    data[loops[ok]] = uv[ok]
    layer.data.foreach_set("uv", data.ravel())
    # A corner two triangles of one face put in different charts (xatlas cut a warped quad or
    # an n-gon): Blender keeps one UV per corner, so one triangle shows misplaced texels.
    return int((np.abs(data[loops[ok]] - uv[ok]) > 1e-6).any(axis=1).sum())


def _safe_filename(name):
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def _save_half_exr(image, path, scene):
    """Write ``image`` as a half-float OpenEXR file (through the scene's output settings, which
    are put back) and point the image at it. EXR is written linear: no view transform."""
    settings = scene.render.image_settings
    saved = (settings.file_format, settings.color_depth, settings.exr_codec)
    try:
        settings.file_format = "OPEN_EXR"
        settings.color_depth = "16"
        settings.exr_codec = "ZIP"
        image.save_render(path, scene=scene)
    finally:
        settings.file_format, settings.color_depth, settings.exr_codec = saved
    image.filepath_raw = path
    image.source = "FILE"
    image.reload()


def write_lightmaps(export, result, groups, targets, lightmaps, uv_name, save, scene=None):
    """Write the UV layers (where xatlas made them), the images (packed, or saved as OpenEXR
    beside the .blend, 32-bit or half float) and the tags Clear and re-bakes read.

    save : "PACK", "EXR" or "EXR_HALF". Returns (images, notes).
    """
    import os

    notes = []
    if save != "PACK" and not bpy.data.filepath:
        notes.append("The .blend is not saved yet, so the lightmaps were packed into it instead "
                     "of saved beside it as OpenEXR")
        save = "PACK"
    images = []
    geo = result.scene.geometry
    for g, target, lm in zip(groups, targets, lightmaps):
        if g.source == "XATLAS":
            for k, obj in g.objects:
                sel = np.flatnonzero(geo.face_object[target.face] == k)
                loops = geo.face_loops[target.face[sel][:, None], target.corner[sel]]
                split = _write_uv_layer(obj.data, uv_name, loops, target.uv[sel])
                if split:
                    notes.append(f"Object '{obj.name}': {split} face corner(s) lie on a lightmap "
                                 "chart seam inside one face (a warped quad or n-gon): part of "
                                 "that face shows another place's light; triangulate the object "
                                 "for an exact lightmap")
        image = bpy.data.images.get(g.image_name)     # ours: plan_lightmaps refused others
        if image is not None and tuple(image.size) != (g.width, g.height):
            bpy.data.images.remove(image)
            image = None
        if image is None:
            image = bpy.data.images.new(g.image_name, g.width, g.height, alpha=False,
                                        float_buffer=True)
            image[TAG] = {"created": True}
            image.use_fake_user = True   # kept in the file without a material using it
        if save == "PACK" and image.source == "FILE" and image.packed_file is None:
            # Saved as a file by an earlier bake: back to an image of its own pixels.
            image.source = "GENERATED"
            image.generated_width, image.generated_height = g.width, g.height
            image.use_generated_float = True
        image.colorspace_settings.name = "Non-Color"
        rgba = np.ones((g.height, g.width, 4), np.float32)
        rgba[..., :3] = lm.image
        image.pixels.foreach_set(rgba.ravel())
        saved = False
        if save in ("EXR", "EXR_HALF"):
            folder = bpy.path.abspath("//" + LIGHTMAP_FOLDER)
            path = os.path.join(folder, _safe_filename(g.image_name) + ".exr")
            try:
                os.makedirs(folder, exist_ok=True)
                if image.packed_file is not None:
                    image.unpack(method="REMOVE")
                if save == "EXR":
                    image.filepath_raw = path
                    image.file_format = "OPEN_EXR"
                    image.save()
                else:
                    _save_half_exr(image, path, scene)
                image.filepath = bpy.path.relpath(path)
                saved = True
            except (OSError, RuntimeError) as exc:
                # The bake is done and the other results written: keep this one in the file.
                notes.append(f"Lightmap '{g.image_name}' could not be saved to {path} ({exc}); "
                             "it was packed into the .blend instead")
                image.source = "GENERATED"
                image.generated_width, image.generated_height = g.width, g.height
                image.use_generated_float = True
                image.colorspace_settings.name = "Non-Color"
                image.pixels.foreach_set(rgba.ravel())
        if not saved:
            image.file_format = "OPEN_EXR"
            image.pack()
        image.update()
        images.append(image)
        for _, obj in g.objects:
            mesh = obj.data
            tag = dict(mesh.get(TAG, {}))
            ours = g.source != "USER"
            tag["lightmap"] = {"uv": uv_name if ours else "", "key": g.key, "image": image.name,
                               "width": g.width, "height": g.height,
                               "user_uv": "" if ours else uv_name}
            mesh[TAG] = tag
        if lm.overlapping:
            notes.append(f"Lightmap '{g.image_name}': {lm.overlapping} texel(s) lie under two "
                         "triangles (overlapping UVs); each shows one of them")
    return images, notes


def _base_color(tree, output):
    """The socket or colour that feeds the surface's base colour (Principled 'Base Color',
    Diffuse 'Color') behind ``output``: (socket or None, RGB tuple)."""
    surface = output.inputs.get("Surface") if output is not None else None
    if surface is None or not surface.is_linked:
        return None, (0.8, 0.8, 0.8)
    node = surface.links[0].from_node
    for name in ("Base Color", "Color"):
        sock = node.inputs.get(name)
        if sock is not None and getattr(sock, "type", "") == "RGBA":
            if sock.is_linked:
                return sock.links[0].from_socket, (0.8, 0.8, 0.8)
            return None, tuple(sock.default_value[:3])
    return None, (0.8, 0.8, 0.8)


def _lightmap_display_material(source, image, uv_name, obj_name, multiply=False):
    """A copy of ``source`` (or a new material) whose active output shows the lightmap:
    UV Map → Image Texture (linear, extend) → Emission, or for an irradiance lightmap the
    texture × the material's base colour (its texture, if one drives it) → Emission."""
    if source is not None:
        mat = source.copy()
        mat.name = f"{source.name} · {obj_name} lightmap"
    else:
        mat = bpy.data.materials.new(f"{obj_name} lightmap")
    mat[TAG] = {"created": True}
    if mat.node_tree is None:
        mat.use_nodes = True
    tree = mat.node_tree
    previous = _active_output(tree)
    x = (previous.location.x if previous else 300) + 250
    uv = tree.nodes.new("ShaderNodeUVMap")
    uv.name = uv.label = NODE_PREFIX + "Lightmap UV"
    uv.uv_map = uv_name
    tex = tree.nodes.new("ShaderNodeTexImage")
    tex.name = tex.label = NODE_PREFIX + "Lightmap"
    tex.image = image
    tex.interpolation = "Linear"
    tex.extension = "EXTEND"
    emit = tree.nodes.new("ShaderNodeEmission")
    emit.name = emit.label = NODE_PREFIX + "Emission"
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    out.name = out.label = NODE_PREFIX + "Output"
    out.target = "ALL"
    uv.location, tex.location = (x, 300), (x + 200, 300)
    emit.location, out.location = (x + 500, 300), (x + 700, 300)
    tree.links.new(uv.outputs["UV"], tex.inputs["Vector"])
    if multiply:
        socket, rgb = _base_color(tree, previous)
        mul = tree.nodes.new("ShaderNodeVectorMath")
        mul.name = mul.label = NODE_PREFIX + "Lightmap × Albedo"
        mul.operation = "MULTIPLY"
        mul.location = (x + 350, 300)
        tree.links.new(tex.outputs["Color"], mul.inputs[0])
        if socket is not None:
            tree.links.new(socket, mul.inputs[1])
        else:
            mul.inputs[1].default_value = rgb
        tree.links.new(mul.outputs["Vector"], emit.inputs["Color"])
    else:
        tree.links.new(tex.outputs["Color"], emit.inputs["Color"])
    tree.links.new(emit.outputs["Emission"], out.inputs["Surface"])
    for node in tree.nodes:
        if node.bl_idname == "ShaderNodeOutputMaterial":
            node.is_active_output = node is out
    out.is_active_output = True
    return mat


def hook_lightmap_materials(groups, images, uv_name, multiply=False):
    """Show each object's lightmap in the viewport and renders without touching the user's
    materials: every material slot of the object gets, at object level, a display copy of its
    material (see :func:`_lightmap_display_material`). :func:`clear` puts the slots back and
    removes the copies."""
    for g, image in zip(groups, images):
        layer = uv_name
        for _, obj in g.objects:
            tag = dict(obj.get(TAG, {}))
            if "lightmap_slots" in tag:     # a re-bake: restore first, then hook anew
                _restore_slots(obj)
                tag = dict(obj.get(TAG, {}))
            slots = []
            if not obj.material_slots:
                obj.data.materials.append(None)
                obj.data[TAG] = dict(obj.data.get(TAG, {}), added_slot=True)
            for slot in obj.material_slots:
                original = slot.material
                slots.append({"link": slot.link,
                              "object_material": (slot.material.name if slot.link == "OBJECT"
                                                  and slot.material else "")})
                mat = _lightmap_display_material(original, image, layer, obj.name, multiply)
                slot.link = "OBJECT"
                slot.material = mat
            tag["lightmap_slots"] = slots
            obj[TAG] = tag


def _restore_slots(obj):
    tag = dict(obj.get(TAG, {}))
    saved = tag.pop("lightmap_slots", None)
    if saved is None:
        return False
    for slot, rec in zip(obj.material_slots, saved):
        shown = slot.material if slot.link == "OBJECT" else None
        slot.link = "OBJECT"
        slot.material = bpy.data.materials.get(rec["object_material"]) if rec["object_material"] else None
        slot.link = rec["link"]
        if shown is not None and shown.get(TAG) is not None and shown.users == 0:
            bpy.data.materials.remove(shown)
    if tag:
        obj[TAG] = tag
    else:
        del obj[TAG]
    return True


def clear_lightmaps(scene):
    """Remove the lightmap UV layers, images and display materials bakes created, and restore
    the material slots; returns the number of datablocks cleaned."""
    cleaned = 0
    for obj in scene.objects:
        if obj.get(TAG) is not None and "lightmap_slots" in obj[TAG]:
            _restore_slots(obj)
            cleaned += 1
        if obj.type != "MESH":
            continue
        mesh = obj.data
        tag = mesh.get(TAG)
        if tag is None or "lightmap" not in tag:
            continue
        tag = dict(tag)
        lm = dict(tag.pop("lightmap"))
        if lm.get("uv") and lm["uv"] in mesh.uv_layers:
            mesh.uv_layers.remove(mesh.uv_layers[lm["uv"]])
        if tag.pop("added_slot", False) and len(mesh.materials) and mesh.materials[-1] is None:
            _pop_material(mesh, len(mesh.materials) - 1)
        if tag:
            mesh[TAG] = tag
        else:
            del mesh[TAG]
        cleaned += 1
    for image in list(bpy.data.images):
        if image.get(TAG) is not None and image[TAG].get("created"):
            bpy.data.images.remove(image)
            cleaned += 1
    return cleaned
