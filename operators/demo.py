"""Built-in demo scenes as Blender objects (the Cornell box), and a render of a baked scene."""
import math

import bpy
import mathutils
import numpy as np

from ..core import demo_scenes


def new_material(name, reflectance, emission=(0.0, 0.0, 0.0), strength=1.0):
    """A Diffuse BSDF material, or an Emission one where ``emission`` is non-zero."""
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:  # Blender 4.2
        mat.use_nodes = True
    tree = mat.node_tree
    tree.nodes.clear()
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    if max(emission) > 0 and max(reflectance) > 0:
        # Emits and reflects (the furnace box): Diffuse + Emission through an Add Shader.
        add = tree.nodes.new("ShaderNodeAddShader")
        em = tree.nodes.new("ShaderNodeEmission")
        em.inputs["Color"].default_value = (*emission, 1.0)
        em.inputs["Strength"].default_value = strength
        diffuse = tree.nodes.new("ShaderNodeBsdfDiffuse")
        diffuse.inputs["Color"].default_value = (*reflectance, 1.0)
        tree.links.new(diffuse.outputs["BSDF"], add.inputs[0])
        tree.links.new(em.outputs["Emission"], add.inputs[1])
        tree.links.new(add.outputs["Shader"], out.inputs["Surface"])
    elif max(emission) > 0:
        node = tree.nodes.new("ShaderNodeEmission")
        node.inputs["Color"].default_value = (*emission, 1.0)
        node.inputs["Strength"].default_value = strength
        tree.links.new(node.outputs["Emission"], out.inputs["Surface"])
    else:
        node = tree.nodes.new("ShaderNodeBsdfDiffuse")
        node.inputs["Color"].default_value = (*reflectance, 1.0)
        tree.links.new(node.outputs["BSDF"], out.inputs["Surface"])
    mat.diffuse_color = (*reflectance, 1.0)
    return mat


def mesh_object(name, vertices, faces, material=None, collection=None):
    """A mesh object from (v, 3) vertices and (f, 3|4) faces (−1 pads dropped)."""
    mesh = bpy.data.meshes.new(name)
    polys = [[int(i) for i in f if i >= 0] for f in np.asarray(faces)]
    mesh.from_pydata([tuple(map(float, v)) for v in vertices], [], polys)
    mesh.update()
    if material is not None:
        mesh.materials.append(material)
    obj = bpy.data.objects.new(name, mesh)
    (collection or bpy.context.scene.collection).objects.link(obj)
    return obj


def build_specs(specs, materials):
    """Blender objects for core :class:`MeshSpec` s; materials: name → (ρ, Le)."""
    mats = {}
    for name, (rho, emission) in materials.items():
        # Emission radiance (17, 12, 4) as colour × strength with the colour's max at 1.
        strength = max(emission) if max(emission) > 0 else 1.0
        color = tuple(e / strength for e in emission)
        mats[name] = new_material(name, rho, color, strength)
    return [mesh_object(s.name, s.vertices, s.faces, mats[s.material]) for s in specs]


def black_world(scene):
    world = bpy.data.worlds.new("Black")
    if world.node_tree is None and bpy.app.version < (5, 0, 0):
        world.use_nodes = True
    bg = world.node_tree.nodes.get("Background")
    if bg is not None:
        bg.inputs["Strength"].default_value = 0.0
    world.color = (0, 0, 0)
    scene.world = world


def uniform_world(scene, color=(1.0, 1.0, 1.0), strength=1.0):
    """Give ``scene`` a World of uniform radiance colour × strength (a plain Background)."""
    world = bpy.data.worlds.new("Uniform")
    if world.node_tree is None and bpy.app.version < (5, 0, 0):
        world.use_nodes = True
    bg = world.node_tree.nodes.get("Background")
    bg.inputs["Color"].default_value = tuple(color) + (1.0,)
    bg.inputs["Strength"].default_value = float(strength)
    world.color = tuple(color)
    scene.world = world
    return world


def window_objects(resolution=6, portal=False, sun=None):
    """:func:`demo_scenes.window_room` as Blender objects in the current scene, with an area
    light marked as a portal filling the opening (its −Z side facing into the room) when
    ``portal``, and a sun light of ``sun`` = (strength W/m², direction it shines along) if
    given. Returns the room's objects."""
    objects = build_specs(*demo_scenes.window_room(resolution))
    w = demo_scenes.WINDOW
    if portal:
        data = bpy.data.lights.new("Portal", "AREA")
        data.shape = "RECTANGLE"
        data.size, data.size_y = w["width"], w["height"]
        data.cycles.is_portal = True
        obj = bpy.data.objects.new("Portal", data)
        obj.location = w["centre"]
        obj.rotation_euler = (-math.pi / 2, 0.0, 0.0)   # local −Z → −y: into the room
        bpy.context.scene.collection.objects.link(obj)
    if sun is not None:
        strength, direction = sun
        data = bpy.data.lights.new("Sun", "SUN")
        data.energy = float(strength)
        data.angle = 0.0
        obj = bpy.data.objects.new("Sun", data)
        d = np.asarray(direction, np.float64)
        obj.rotation_euler = mathutils.Vector((-d).tolist()).to_track_quat("Z", "Y").to_euler()
        bpy.context.scene.collection.objects.link(obj)
    return objects


def cornell_scene(resolution=8):
    """Replace the current file's content with the Cornell box, a camera and a black world."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    objects = build_specs(demo_scenes.cornell_box(resolution), demo_scenes.CORNELL_MATERIALS)
    cam_data = bpy.data.cameras.new("Camera")
    cam_data.lens_unit = "FOV"
    cam_data.angle = math.radians(39.3077)
    cam = bpy.data.objects.new("Camera", cam_data)
    cam.location = (0.278, 0.8, 0.273)
    cam.rotation_euler = (math.pi / 2, 0.0, math.pi)
    scene.collection.objects.link(cam)
    scene.camera = cam
    black_world(scene)
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    return objects


#: The lightmap demo: a coarse 3 × 3 × 2.4 m room (every wall one quad) with two boxes on the
#: floor under a 0.6 m square ceiling light of 300 W.
LIGHTMAP_ROOM_LIGHT = {"size": 0.6, "energy": 300.0, "location": (1.5, 1.5, 2.3)}


def lightmap_room_scene():
    """Replace the current file's content with the lightmap demo room, a camera and a black
    world; returns the mesh objects (walls, floor, ceiling, two boxes)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    specs, materials = demo_scenes.shadow_room(1, 1)
    objects = build_specs([s for s in specs if s.name != "Lamp"], materials)
    light = bpy.data.lights.new("Ceiling Light", "AREA")
    light.size = LIGHTMAP_ROOM_LIGHT["size"]
    light.energy = LIGHTMAP_ROOM_LIGHT["energy"]
    lamp = bpy.data.objects.new("Ceiling Light", light)
    lamp.location = LIGHTMAP_ROOM_LIGHT["location"]
    scene.collection.objects.link(lamp)
    cam_data = bpy.data.cameras.new("Camera")
    cam_data.lens = 18.0
    cam = bpy.data.objects.new("Camera", cam_data)
    cam.location = (2.85, 0.15, 2.2)
    cam.rotation_euler = (math.radians(62.0), 0.0, math.radians(45.0))
    scene.collection.objects.link(cam)
    scene.camera = cam
    black_world(scene)
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.view_settings.exposure = -2.5     # radiance ≈ 3–5 on the walls
    return objects


def office_objects(resolution=4):
    """Add the office of :func:`core.demo_scenes.office` to the current file, its floor lamp's
    bulb as a Blender point light: returns (mesh objects, lamp object)."""
    objects = build_specs(*demo_scenes.office(resolution))
    light = bpy.data.lights.new("Lamp", "POINT")
    light.energy = demo_scenes.OFFICE_LAMP["energy"]
    light.shadow_soft_size = demo_scenes.OFFICE_LAMP["radius"]
    lamp = bpy.data.objects.new("Lamp", light)
    lamp.location = demo_scenes.OFFICE_LAMP["location"]
    bpy.context.scene.collection.objects.link(lamp)
    return objects, lamp


DEMOS = {"cornell": cornell_scene, "lightmap-room": lightmap_room_scene}


def render_png(scene, filepath, resolution=512, samples=16):
    """Render with Cycles (camera rays only: the baked light is shown, not recomputed)."""
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = False
    scene.cycles.max_bounces = 0
    scene.render.resolution_x = scene.render.resolution_y = resolution
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "Standard"
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = str(filepath)
    bpy.ops.render.render(write_still=True, scene=scene.name)
