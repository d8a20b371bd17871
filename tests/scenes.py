"""Small Blender scenes built in the tests (each test starts from a fresh file)."""

import bpy
import numpy as np

from radiosity_baker.core.demo_scenes import grid_quad, room_walls, tube
from radiosity_baker.operators.demo import black_world, mesh_object, new_material


def room(size=(2.0, 2.0, 1.5), resolution=6, rho=0.6, window=None, names=None):
    """A closed box room (faces inward), each wall its own grid object; returns the objects.

    window : (x0, x1, y0, y1) in the ceiling to leave open (a hole for a sun), or None.
    """
    sx, sy, sz = size
    mat = new_material("Wall", (rho, rho, rho))
    walls = room_walls(size)
    ceiling = walls.pop("Ceiling")
    objects = [mesh_object(n, *grid_quad(c, resolution, resolution), mat) for n, c in walls.items()]
    if window is None:
        objects.append(mesh_object("Ceiling", *grid_quad(ceiling, resolution, resolution), mat))
    else:
        x0, x1, y0, y1 = window
        xs, ys = (0.0, x0, x1, sx), (0.0, y0, y1, sy)
        off = 0
        verts, faces = [], []
        for a in range(3):
            for b in range(3):
                if a == 1 and b == 1:
                    continue
                v, f = grid_quad([(xs[a], ys[b], sz), (xs[a], ys[b + 1], sz), (xs[a + 1], ys[b + 1], sz),
                                  (xs[a + 1], ys[b], sz)], 2, 2)
                verts.append(v)
                faces.append(f + off)
                off += len(v)
        objects.append(mesh_object("Ceiling", np.concatenate(verts), np.concatenate(faces), mat))
    black_world(bpy.context.scene)
    return objects


def subdivided_triangle(a, b, c, n):
    """Triangle (a, b, c) cut into n² triangles of the same winding → (vertices, faces)."""
    a, b, c = (np.asarray(p, np.float64) for p in (a, b, c))
    ij = [(i, j) for j in range(n + 1) for i in range(n + 1 - j)]
    index = {p: k for k, p in enumerate(ij)}
    verts = np.array([a + (i / n) * (b - a) + (j / n) * (c - a) for i, j in ij])
    faces = []
    for j in range(n):
        for i in range(n - j):
            faces.append((index[i, j], index[i + 1, j], index[i, j + 1]))
            if i + j < n - 1:
                faces.append((index[i + 1, j], index[i + 1, j + 1], index[i, j + 1]))
    return verts, np.array(faces)


def pyramid(name, base, apex, material, n=6):
    """A hollow pyramid without a bottom: 4 triangular sides, normals outward, as one object.

    base : (x0, y0, x1, y1) of its square base at z = 0; apex : (3,). Each side is its own
    n² triangles (not welded to its neighbours, so shading stays flat).
    """
    x0, y0, x1, y1 = base
    ring = [(x0, y0, 0.0), (x1, y0, 0.0), (x1, y1, 0.0), (x0, y1, 0.0)]
    verts, faces, off = [], [], 0
    for k in range(4):   # counter-clockwise seen from above: (edge, apex) winds outward
        v, f = subdivided_triangle(ring[k], ring[(k + 1) % 4], apex, n)
        verts.append(v)
        faces.append(f + off)
        off += len(v)
    return mesh_object(name, np.concatenate(verts), np.concatenate(faces), material)


def open_cylinder(name, center, radius, z0, z1, material, segments=20, rings=4):
    """A tube without caps around the vertical axis through ``center`` (x, y), normals outward."""
    return mesh_object(name, *tube(center, radius, z0, z1, segments, rings), material)


def translucent_material(name, reflectance, transmittance, fac=0.5):
    """Mix Shader of Diffuse BSDF (``reflectance``) and Translucent BSDF (``transmittance``).

    The way a lampshade is usually built: ρ = (1 − fac)·reflectance, τ = fac·transmittance.
    """
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:  # Blender 4.2
        mat.use_nodes = True
    tree = mat.node_tree
    tree.nodes.clear()
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    diffuse = tree.nodes.new("ShaderNodeBsdfDiffuse")
    diffuse.inputs["Color"].default_value = (*reflectance, 1.0)
    translucent = tree.nodes.new("ShaderNodeBsdfTranslucent")
    translucent.inputs["Color"].default_value = (*transmittance, 1.0)
    mix = tree.nodes.new("ShaderNodeMixShader")
    mix.inputs["Fac"].default_value = fac
    tree.links.new(diffuse.outputs["BSDF"], mix.inputs[1])
    tree.links.new(translucent.outputs["BSDF"], mix.inputs[2])
    tree.links.new(mix.outputs["Shader"], out.inputs["Surface"])
    mat.diffuse_color = (*reflectance, 1.0)
    return mat


def add_light(kind, location, rotation=(0.0, 0.0, 0.0), **props):
    data = bpy.data.lights.new(kind.title(), kind)
    for k, v in props.items():
        setattr(data, k, v)
    obj = bpy.data.objects.new(kind.title(), data)
    obj.location = location
    obj.rotation_euler = rotation
    bpy.context.scene.collection.objects.link(obj)
    return obj


def raw_mesh(name, vertices, faces, material, edges=()):
    """A mesh object exactly as given: faces may repeat a vertex, ``edges`` may be loose.

    Unlike ``mesh_object`` nothing is dropped or checked (``from_pydata`` without ``validate``),
    so a test can hand the exporter the defects users make.
    """
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([tuple(map(float, v)) for v in vertices], [tuple(e) for e in edges],
                     [tuple(int(i) for i in f) for f in faces])
    mesh.update()
    mesh.materials.append(material)
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def box(name, lo, hi, material, bottom=None, open_bottom=False):
    """An axis-aligned box from ``lo`` to ``hi`` as one object, normals outward; its bottom face
    (the first) takes material ``bottom`` where given (a luminaire's emitting panel), or is left
    out with ``open_bottom``."""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    verts = [(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0),
             (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)]
    faces = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    obj = mesh_object(name, np.array(verts), np.array(faces[1:] if open_bottom else faces), material)
    if bottom is not None and not open_bottom:
        obj.data.materials.append(bottom)
        obj.data.polygons[0].material_index = 1
    return obj


def quad(name, corners, material):
    """One quad (4 corners, counter-clockwise around its normal) as an object."""
    return mesh_object(name, np.array(corners, np.float64), np.array([[0, 1, 2, 3]]), material)
