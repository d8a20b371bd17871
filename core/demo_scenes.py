"""Built-in scenes as plain numpy meshes: the Cornell box and test rooms.

Used by the demo command (which turns them into Blender objects), the benchmarks and the core
tests. Units are metres, Z up.
"""
from dataclasses import dataclass
from typing import Dict, List, Tuple

import numpy as np

from .scene import Geometry, Lights, Materials, Scene


@dataclass(frozen=True)
class MeshSpec:
    """One object: vertices (v, 3) float64, quad faces (f, 4) int64, one material name."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    material: str


#: name → (reflectance RGB, emitted radiance RGB). Cornell Box Data colours (pbrt-v4 / Tungsten).
CORNELL_MATERIALS: Dict[str, Tuple[tuple, tuple]] = {
    "White": ((0.725, 0.71, 0.68), (0.0, 0.0, 0.0)),
    "Red": ((0.63, 0.065, 0.05), (0.0, 0.0, 0.0)),
    "Green": ((0.14, 0.45, 0.091), (0.0, 0.0, 0.0)),
    "Light": ((0.0, 0.0, 0.0), (17.0, 12.0, 4.0)),
}


def grid_quad(corners, nu, nv):
    """A bilinear grid of nu × nv quads over 4 corners (4, 3) → (vertices, faces)."""
    u = np.linspace(0, 1, nu + 1)
    v = np.linspace(0, 1, nv + 1)
    uu, vv = np.meshgrid(u, v)
    uu, vv = uu.ravel()[:, None], vv.ravel()[:, None]
    c = np.asarray(corners, np.float64)
    verts = (1 - uu) * (1 - vv) * c[0] + uu * (1 - vv) * c[1] + uu * vv * c[2] + (1 - uu) * vv * c[3]
    i, j = np.meshgrid(np.arange(nu), np.arange(nv))
    i, j = i.ravel(), j.ravel()
    w = nu + 1
    faces = np.stack([j * w + i, j * w + i + 1, (j + 1) * w + i + 1, (j + 1) * w + i], axis=1)
    return verts, faces


def _merge(parts):
    verts, faces, off = [], [], 0
    for v, f in parts:
        verts.append(v)
        faces.append(f + off)
        off += len(v)
    return np.concatenate(verts), np.concatenate(faces)


def _cornell(p):
    """Cornell data (mm, Y up) → metres, Z up: (x, y, z) ↦ (x, −z, y) / 1000."""
    p = np.asarray(p, np.float64)
    return np.stack([p[:, 0], -p[:, 2], p[:, 1]], axis=1) / 1000.0


def cornell_box(resolution: int = 8) -> List[MeshSpec]:
    """The Cornell box (published geometry), light just above a hole in the ceiling.

    Every wall is a ``resolution × resolution`` grid; each block face is its own grid (faces of a
    block do not share vertices, so every corner has one normal). The light sits 0.5 mm above the
    ceiling's hole, facing down.
    """
    n = resolution
    specs = []

    def add(name, quads, mat, res=None):
        parts = []
        for q in quads:
            q = _cornell(q)
            if res is None:
                size = max(np.linalg.norm(q[1] - q[0]), np.linalg.norm(q[2] - q[1]))
                r = max(1, int(round(n * size / 0.55)))
                parts.append(grid_quad(q, r, r))
            else:
                parts.append(grid_quad(q, *res))
        v, f = _merge(parts)
        specs.append(MeshSpec(name, v, f, mat))

    add("Floor", [[(552.8, 0, 0), (0, 0, 0), (0, 0, 559.2), (549.6, 0, 559.2)]], "White", (n, n))
    add("BackWall", [[(549.6, 0, 559.2), (0, 0, 559.2), (0, 548.8, 559.2), (556, 548.8, 559.2)]],
        "White", (n, n))
    add("RightWall", [[(0, 0, 559.2), (0, 0, 0), (0, 548.8, 0), (0, 548.8, 559.2)]], "Green", (n, n))
    add("LeftWall", [[(552.8, 0, 0), (549.6, 0, 559.2), (556, 548.8, 559.2), (556, 548.8, 0)]],
        "Red", (n, n))
    # Ceiling with a hole for the light: 8 rectangles around x ∈ [213, 343], z ∈ [227, 332].
    xs, zs, y = (556.0, 343.0, 213.0, 0.0), (0.0, 227.0, 332.0, 559.2), 548.8
    ceiling = []
    for a in range(3):
        for b in range(3):
            if a == 1 and b == 1:
                continue
            x0, x1, z0, z1 = xs[a], xs[a + 1], zs[b], zs[b + 1]
            ceiling.append([(x0, y, z0), (x0, y, z1), (x1, y, z1), (x1, y, z0)])
    add("Ceiling", ceiling, "White")
    add("Light", [[(343, 549.3, 227), (343, 549.3, 332), (213, 549.3, 332), (213, 549.3, 227)]],
        "Light", (2, 2))
    short = [[(130, 165, 65), (82, 165, 225), (240, 165, 272), (290, 165, 114)],
             [(290, 0, 114), (290, 165, 114), (240, 165, 272), (240, 0, 272)],
             [(130, 0, 65), (130, 165, 65), (290, 165, 114), (290, 0, 114)],
             [(82, 0, 225), (82, 165, 225), (130, 165, 65), (130, 0, 65)],
             [(240, 0, 272), (240, 165, 272), (82, 165, 225), (82, 0, 225)]]
    tall = [[(423, 330, 247), (265, 330, 296), (314, 330, 456), (472, 330, 406)],
            [(423, 0, 247), (423, 330, 247), (472, 330, 406), (472, 0, 406)],
            [(472, 0, 406), (472, 330, 406), (314, 330, 456), (314, 0, 456)],
            [(314, 0, 456), (314, 330, 456), (265, 330, 296), (265, 0, 296)],
            [(265, 0, 296), (265, 330, 296), (423, 330, 247), (423, 0, 247)]]
    add("ShortBlock", short, "White")
    add("TallBlock", tall, "White")
    return specs


def closed_box(size=(1.0, 1.0, 1.0), resolution=4, material="Box"):
    """Six inward-facing faces of an axis-aligned box at the origin, each a separate object."""
    sx, sy, sz = (s / 2 for s in size)
    faces = {
        "Bottom": [(-sx, -sy, -sz), (sx, -sy, -sz), (sx, sy, -sz), (-sx, sy, -sz)],
        "Top": [(-sx, -sy, sz), (-sx, sy, sz), (sx, sy, sz), (sx, -sy, sz)],
        "Front": [(-sx, -sy, -sz), (-sx, -sy, sz), (sx, -sy, sz), (sx, -sy, -sz)],
        "Back": [(-sx, sy, -sz), (sx, sy, -sz), (sx, sy, sz), (-sx, sy, sz)],
        "Left": [(-sx, -sy, -sz), (-sx, sy, -sz), (-sx, sy, sz), (-sx, -sy, sz)],
        "Right": [(sx, -sy, -sz), (sx, -sy, sz), (sx, sy, sz), (sx, sy, -sz)],
    }
    return [MeshSpec(name, *grid_quad(c, resolution, resolution), material)
            for name, c in faces.items()]


def to_scene(specs: List[MeshSpec], materials: Dict[str, Tuple[tuple, tuple]],
             lights: Lights = Lights()) -> Scene:
    """Concatenate mesh specs into a core :class:`Scene` (no Blender involved)."""
    names = tuple(materials)
    verts, faces, fobj, fmat, floops = [], [], [], [], []
    off = 0
    for k, s in enumerate(specs):
        f = np.asarray(s.faces, np.int64)
        verts.append(np.asarray(s.vertices, np.float64))
        faces.append(np.where(f >= 0, f + off, -1))   # keep triangles' −1 pads
        fobj.append(np.full(len(f), k, np.int32))
        fmat.append(np.full(len(f), names.index(s.material), np.int32))
        floops.append(np.arange(4 * len(f)).reshape(-1, 4))
        off += len(s.vertices)
    geo = Geometry(np.concatenate(verts), np.concatenate(faces), np.concatenate(fobj),
                   np.concatenate(fmat), np.concatenate(floops), tuple(s.name for s in specs))
    mats = Materials(names, np.array([materials[n][0] for n in names], np.float64),
                     np.array([materials[n][1] for n in names], np.float64))
    return Scene(geo, mats, lights)


#: Materials of :func:`shadow_room`: name → (reflectance RGB, emitted radiance RGB).
SHADOW_MATERIALS: Dict[str, Tuple[tuple, tuple]] = {
    "Wall": ((0.7, 0.7, 0.7), (0.0, 0.0, 0.0)),
    "Floor": ((0.6, 0.55, 0.5), (0.0, 0.0, 0.0)),
    "Box": ((0.5, 0.5, 0.6), (0.0, 0.0, 0.0)),
    "Lamp": ((0.0, 0.0, 0.0), (60.0, 60.0, 60.0)),
}


def _box_on_floor(name, x0, y0, x1, y1, height, material="Box"):
    """Four sides and a top (no bottom: it stands on the floor), normals outward."""
    a, b, c, d = (x0, y0), (x1, y0), (x1, y1), (x0, y1)
    quads = [
        [(*a, 0), (*b, 0), (*b, height), (*a, height)],
        [(*b, 0), (*c, 0), (*c, height), (*b, height)],
        [(*c, 0), (*d, 0), (*d, height), (*c, height)],
        [(*d, 0), (*a, 0), (*a, height), (*d, height)],
        [(*a, height), (*b, height), (*c, height), (*d, height)],
    ]
    verts = np.array([p for q in quads for p in q], np.float64)
    return MeshSpec(name, verts, np.arange(20).reshape(5, 4), material)


def tube(center, radius, z0, z1, segments=20, rings=4):
    """A welded tube without caps around the vertical axis through ``center`` (x, y), normals
    outward: (vertices (segments·(rings + 1), 3), quads (segments·rings, 4))."""
    theta = 2 * np.pi * np.arange(segments) / segments
    z = np.linspace(z0, z1, rings + 1)
    verts = np.array([(center[0] + radius * np.cos(t), center[1] + radius * np.sin(t), h)
                      for h in z for t in theta])
    k, r = np.meshgrid(np.arange(segments), np.arange(rings))
    k, r = k.ravel(), r.ravel()
    k1 = (k + 1) % segments
    # (around, up) winds outward: tangent × z = radial direction.
    return verts, np.stack([r * segments + k, r * segments + k1, (r + 1) * segments + k1,
                            (r + 1) * segments + k], axis=1)


def room_walls(size):
    """Corners (4, 3) of the six inward-facing walls of a box room ``size`` = (x, y, z) with a
    corner at the origin: name → corners, in the order Floor, Front, Back, Left, Right, Ceiling."""
    sx, sy, sz = size
    return {
        "Floor": [(0, 0, 0), (sx, 0, 0), (sx, sy, 0), (0, sy, 0)],
        "Front": [(0, 0, 0), (0, 0, sz), (sx, 0, sz), (sx, 0, 0)],
        "Back": [(0, sy, 0), (sx, sy, 0), (sx, sy, sz), (0, sy, sz)],
        "Left": [(0, 0, 0), (0, sy, 0), (0, sy, sz), (0, 0, sz)],
        "Right": [(sx, 0, 0), (sx, 0, sz), (sx, sy, sz), (sx, sy, 0)],
        "Ceiling": [(0, 0, sz), (0, sy, sz), (sx, sy, sz), (sx, 0, sz)],
    }


def shadow_room(floor_resolution=4, wall_resolution=4):
    """Sharp shadows: two boxes on the floor of a closed 3 × 3 × 2.4 m room under a small lamp.

    The lamp is a 0.25 m square emitter 0.1 m under the ceiling, facing down (mesh emission is
    two-sided, as in Cycles). The floor is its own ``floor_resolution``² grid so a benchmark can
    compare it with a much denser copy. Returns (specs, materials).
    """
    sx, sy, sz = 3.0, 3.0, 2.4
    walls = room_walls((sx, sy, sz))
    specs = [MeshSpec("Floor", *grid_quad(walls.pop("Floor"), floor_resolution, floor_resolution),
                      "Floor")]
    specs += [MeshSpec(n, *grid_quad(c, wall_resolution, wall_resolution), "Wall")
              for n, c in walls.items()]
    specs.append(_box_on_floor("BoxA", 0.7, 0.8, 1.3, 1.4, 0.6))
    specs.append(_box_on_floor("BoxB", 1.8, 1.6, 2.2, 2.3, 0.9))
    h = 0.125
    lamp = np.array([(1.5 - h, 1.5 - h, sz - 0.1), (1.5 - h, 1.5 + h, sz - 0.1),
                     (1.5 + h, 1.5 + h, sz - 0.1), (1.5 + h, 1.5 - h, sz - 0.1)])
    specs.append(MeshSpec("Lamp", lamp, np.array([[0, 1, 2, 3]]), "Lamp"))
    return specs, SHADOW_MATERIALS


def bright_room(rho=0.9, resolution=3):
    """:func:`shadow_room` with every surface of reflectance ``rho``: a bright interior whose
    light takes many bounces to settle (the overshooting benchmark). Returns (specs, materials)."""
    specs, mats = shadow_room(resolution, resolution)
    grey = (float(rho),) * 3
    return specs, {name: (grey if emit == (0.0, 0.0, 0.0) else refl, emit)
                   for name, (refl, emit) in mats.items()}
