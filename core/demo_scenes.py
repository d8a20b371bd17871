"""Built-in scenes as plain numpy meshes: the Cornell box and test rooms.

Used by the demo command (which turns them into Blender objects), the benchmarks and the core
tests. Units are metres, Z up.
"""
from dataclasses import dataclass
from typing import Dict, List, Tuple

import numpy as np

from .scene import POINT, Geometry, Lights, Materials, Scene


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


WINDOW_MATERIALS: Dict[str, Tuple[tuple, tuple]] = {
    "Wall": ((0.8, 0.8, 0.8), (0.0, 0.0, 0.0)),
    "Floor": ((0.6, 0.45, 0.3), (0.0, 0.0, 0.0)),
}


def _wall_with_hole(corners, hole, resolution):
    """A wall quad (4, 3) with a rectangular hole ``hole`` = (u0, u1, v0, v1) in its bilinear
    parameters: the 8 rectangles around it, each a grid of about ``resolution`` cells per wall
    width → (vertices, faces)."""
    c = np.asarray(corners, np.float64)
    us = (0.0, hole[0], hole[1], 1.0)
    vs = (0.0, hole[2], hole[3], 1.0)

    def at(u, v):
        return (1 - u) * (1 - v) * c[0] + u * (1 - v) * c[1] + u * v * c[2] + (1 - u) * v * c[3]

    parts = []
    for a in range(3):
        for b in range(3):
            if a == 1 and b == 1:
                continue
            u0, u1, v0, v1 = us[a], us[a + 1], vs[b], vs[b + 1]
            q = [at(u0, v0), at(u1, v0), at(u1, v1), at(u0, v1)]
            parts.append(grid_quad(q, max(1, int(round(resolution * (u1 - u0)))),
                                   max(1, int(round(resolution * (v1 - v0))))))
    return _merge(parts)


#: The window of :func:`window_room`: centre, width (x), height (z); it looks out along +y.
WINDOW = dict(centre=(1.5, 3.0, 1.3), width=1.0, height=1.0)


def window_room(resolution=6):
    """A closed 3 × 3 × 2.4 m room with a 1 × 1 m window opening (no glass) in its back wall,
    lit by whatever lies outside (the World, a sun). Walls face inwards; each is a
    ``resolution``² grid (the back wall's grid runs around the opening). Returns (specs,
    materials); the opening is :data:`WINDOW`.
    """
    sx, sy, sz = 3.0, 3.0, 2.4
    walls = room_walls((sx, sy, sz))
    w = WINDOW
    u0 = (w["centre"][0] - w["width"] / 2) / sx
    v0 = (w["centre"][2] - w["height"] / 2) / sz
    hole = (u0, u0 + w["width"] / sx, v0, v0 + w["height"] / sz)
    specs = [MeshSpec("Floor", *grid_quad(walls.pop("Floor"), resolution, resolution), "Floor"),
             MeshSpec("Back", *_wall_with_hole(walls.pop("Back"), hole, resolution), "Wall")]
    specs += [MeshSpec(n, *grid_quad(c, resolution, resolution), "Wall") for n, c in walls.items()]
    return specs, WINDOW_MATERIALS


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


# ---------------------------------------------------------------------------------------------
# Benchmark scenes (bench/speed.py): an office, a furnace box and a large floor plan.


def triangulated(spec: MeshSpec) -> MeshSpec:
    """The spec with every quad split along its 0–2 diagonal (triangles padded with −1)."""
    f = np.asarray(spec.faces, np.int64)
    quad = f[:, 3] >= 0
    a = f[:, [0, 1, 2]]
    b = f[quad][:, [0, 2, 3]]
    tris = np.concatenate([a, b])
    return MeshSpec(spec.name, spec.vertices, np.concatenate([tris, -np.ones((len(tris), 1), np.int64)], 1),
                    spec.material)


def box_mesh(name, lo, hi, material, resolution=1, open_bottom=False):
    """A closed axis-aligned box from ``lo`` to ``hi`` (3,), normals outward, each side a
    ``resolution``-per-metre grid (at least 1 cell); without its bottom when ``open_bottom``."""
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    sides = [
        [(x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)],       # top
        [(x0, y0, z0), (x1, y0, z0), (x1, y0, z1), (x0, y0, z1)],       # −y
        [(x1, y0, z0), (x1, y1, z0), (x1, y1, z1), (x1, y0, z1)],       # +x
        [(x1, y1, z0), (x0, y1, z0), (x0, y1, z1), (x1, y1, z1)],       # +y
        [(x0, y1, z0), (x0, y0, z0), (x0, y0, z1), (x0, y1, z1)],       # −x
    ]
    if not open_bottom:
        sides.append([(x0, y0, z0), (x0, y1, z0), (x1, y1, z0), (x1, y0, z0)])
    parts = []
    for c in sides:
        c = np.asarray(c, np.float64)
        nu = max(1, int(round(resolution * np.linalg.norm(c[1] - c[0]))))
        nv = max(1, int(round(resolution * np.linalg.norm(c[3] - c[0]))))
        parts.append(grid_quad(c, nu, nv))
    return MeshSpec(name, *_merge(parts), material)


def uv_sphere(name, center, radius, material, segments=24, rings=12):
    """A welded UV sphere (triangles at the poles, quads between), normals outward."""
    c = np.asarray(center, np.float64)
    theta = np.pi * np.arange(1, rings) / rings
    phi = 2 * np.pi * np.arange(segments) / segments
    ring = np.stack([np.sin(theta)[:, None] * np.cos(phi)[None], np.sin(theta)[:, None]
                     * np.sin(phi)[None], np.repeat(np.cos(theta)[:, None], segments, 1)], -1)
    verts = np.concatenate([[c + (0, 0, radius)], c + radius * ring.reshape(-1, 3),
                            [c - (0, 0, radius)]])
    k = np.arange(segments)
    k1 = (k + 1) % segments
    top = np.stack([np.zeros(segments, np.int64), 1 + k, 1 + k1, -np.ones(segments, np.int64)], 1)
    faces = [top]
    for r in range(rings - 2):
        a, b = 1 + r * segments, 1 + (r + 1) * segments
        faces.append(np.stack([a + k, b + k, b + k1, a + k1], 1))
    last = len(verts) - 1
    a = 1 + (rings - 2) * segments
    faces.append(np.stack([a + k, np.full(segments, last), a + k1, -np.ones(segments, np.int64)], 1))
    return MeshSpec(name, verts, np.concatenate(faces), material)


def _translated(spec, offset, name=None):
    return MeshSpec(name or spec.name, spec.vertices + np.asarray(offset, np.float64), spec.faces,
                    spec.material)


#: Materials of :func:`office` and :func:`floor_plan`: name → (reflectance, emitted radiance).
OFFICE_MATERIALS: Dict[str, Tuple[tuple, tuple]] = {
    "Wall": ((0.75, 0.73, 0.68), (0.0, 0.0, 0.0)),
    "Floor": ((0.45, 0.33, 0.22), (0.0, 0.0, 0.0)),
    "Ceiling": ((0.8, 0.8, 0.8), (0.0, 0.0, 0.0)),
    "Wood": ((0.55, 0.38, 0.2), (0.0, 0.0, 0.0)),
    "Blue": ((0.15, 0.25, 0.6), (0.0, 0.0, 0.0)),
    "Metal": ((0.3, 0.3, 0.32), (0.0, 0.0, 0.0)),
    "Luminaire": ((0.0, 0.0, 0.0), (12.0, 11.5, 10.5)),
}


def _furniture(x, y, res, detail=1.0, shade="tube"):
    """A table with four legs, two chairs, a shelf and a floor lamp (pole and shade: an open
    ``"tube"`` around the bulb, or a closed ``"globe"`` without one) for a room whose lower
    corner is (x, y); returns specs (object names without the room prefix)."""
    o = np.array([x, y, 0.0])
    out = [box_mesh("Table", o + (1.6, 1.5, 0.72), o + (3.2, 2.4, 0.76), "Wood", res)]
    for i, (lx, ly) in enumerate([(1.65, 1.55), (3.11, 1.55), (1.65, 2.31), (3.11, 2.31)]):
        out.append(box_mesh(f"Leg{i}", o + (lx, ly, 0.0), o + (lx + 0.04, ly + 0.04, 0.72), "Metal",
                            res, open_bottom=True))
    for i, (cx, cy, back) in enumerate([(2.1, 0.95, -1), (2.7, 2.95, 1)]):
        out.append(box_mesh(f"Seat{i}", o + (cx - 0.22, cy - 0.22, 0.42), o + (cx + 0.22, cy + 0.22, 0.47),
                            "Blue", res))
        by = cy - 0.22 if back < 0 else cy + 0.18
        out.append(box_mesh(f"Back{i}", o + (cx - 0.22, by, 0.47), o + (cx + 0.22, by + 0.04, 0.95),
                            "Blue", res))
    out.append(box_mesh("Shelf", o + (0.1, 3.45, 0.0), o + (1.5, 3.85, 1.9), "Wood", res,
                        open_bottom=True))
    v, f = tube((x + 4.4, y + 0.5), 0.025, 0.0, 1.45, segments=max(6, int(12 * detail)), rings=4)
    out.append(MeshSpec("LampPole", v + 0.0, f, "Metal"))
    if shade == "tube":
        v, f = tube((x + 4.4, y + 0.5), 0.16, 1.5, 1.75, segments=max(8, int(24 * detail)), rings=2)
        out.append(MeshSpec("LampShade", v, f, "Wall"))
    else:
        out.append(uv_sphere("LampShade", (x + 4.4, y + 0.5, 1.62), 0.12, "Wall",
                             segments=max(8, int(24 * detail)), rings=max(4, int(12 * detail))))
    return out


def _luminaires(x, y, size, z):
    """Two 1.2 × 0.3 m ceiling luminaires: a 5 cm housing 1 cm under the ceiling at height z,
    its open bottom closed by an emitting panel facing down."""
    out = []
    for i, cy in enumerate((size[1] * 0.3, size[1] * 0.7)):
        cx = size[0] / 2
        lo, hi = (x + cx - 0.6, y + cy - 0.15, z - 0.06), (x + cx + 0.6, y + cy + 0.15, z - 0.01)
        out.append(box_mesh(f"Housing{i}", lo, hi, "Metal", 1, open_bottom=True))
        c = [(lo[0], lo[1], lo[2]), (lo[0], hi[1], lo[2]), (hi[0], hi[1], lo[2]), (hi[0], lo[1], lo[2])]
        out.append(MeshSpec(f"Luminaire{i}", np.array(c), np.array([[0, 1, 2, 3]]), "Luminaire"))
    return out


#: Where :func:`office` puts its floor lamp's bulb (a Blender point light, inside the open
#: shade), and its power.
OFFICE_LAMP = {"location": (4.4, 0.5, 1.62), "energy": 40.0, "radius": 0.05}


def office_lamp() -> Lights:
    """:data:`OFFICE_LAMP` as core lights: the sphere light the Blender demo places there (its
    radius, Blender's soft falloff), for :func:`to_scene` with :func:`office`."""
    return Lights.concat([dict(names="Lamp", kind=POINT, position=OFFICE_LAMP["location"],
                               direction=(0.0, 0.0, -1.0), axis_u=(1.0, 0.0, 0.0),
                               axis_v=(0.0, 1.0, 0.0), radius=OFFICE_LAMP["radius"],
                               soft_falloff=1.0, power=(OFFICE_LAMP["energy"],) * 3)])


def office(resolution=4):
    """An office, 5 × 4 × 2.8 m: a table with chairs, a shelf, a floor lamp (its bulb is a Blender
    point light, :data:`OFFICE_LAMP`, in an open tube shade) and two ceiling luminaires (emitting
    panels under housings). Walls are
    ``resolution``-per-metre grids. Returns (specs, materials)."""
    size = (5.0, 4.0, 2.8)
    walls = room_walls(size)
    specs = []
    for name, c in walls.items():
        c = np.asarray(c, np.float64)
        nu = max(1, int(round(resolution * np.linalg.norm(c[1] - c[0]))))
        nv = max(1, int(round(resolution * np.linalg.norm(c[3] - c[0]))))
        mat = "Floor" if name == "Floor" else "Ceiling" if name == "Ceiling" else "Wall"
        specs.append(MeshSpec(name, *grid_quad(c, nu, nv), mat))
    specs += _furniture(0.0, 0.0, max(1, resolution // 2))
    specs += _luminaires(0.0, 0.0, size, size[2])
    return specs, OFFICE_MATERIALS


#: Materials of :func:`furnace_box`: every wall reflects ρ and emits Le, so L = Le / (1 − ρ).
FURNACE_MATERIALS: Dict[str, Tuple[tuple, tuple]] = {
    "Furnace": ((0.5, 0.5, 0.5), (1.0, 1.0, 1.0)),
}


def furnace_box(resolution=6):
    """A closed 1 m box, every wall ρ = 0.5 and emitting 1: exact radiance 2 everywhere (the
    white furnace test). Returns (specs, materials)."""
    specs = closed_box((1.0, 1.0, 1.0), resolution, "Furnace")
    return specs, FURNACE_MATERIALS


def _wall_with_door(name, a, b, height, cell, door, material):
    """A vertical wall from ``a`` to ``b`` (x, y) of ``height``, a grid of ``cell``-sized
    triangles; ``door`` = (width, height) opening centred along it, or None. One-faced: its
    normal points left of a→b."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    length = float(np.linalg.norm(b - a))
    nu = max(1, int(round(length / cell)))
    nv = max(1, int(round(height / cell)))
    verts, faces = grid_quad([(*a, 0.0), (*b, 0.0), (*b, height), (*a, height)], nu, nv)
    if door is not None:
        i, j = np.meshgrid(np.arange(nu), np.arange(nv))
        u = (i.ravel() + 0.5) / nu * length
        v = (j.ravel() + 0.5) / nv * height
        hole = (np.abs(u - length / 2) < door[0] / 2) & (v < door[1])
        faces = faces[~hole]
    return MeshSpec(name, verts, faces, material)


def floor_plan(rooms=(5, 4), room_size=(5.0, 4.0, 3.0), cell=0.18, furniture_detail=1.0):
    """A floor of ``rooms[0] × rooms[1]`` furnished offices joined by doors, all triangles: each
    room has the furniture of :func:`office` and one ceiling luminaire pair; the walls between
    rooms are single two-sided sheets with a 1 × 2.1 m door. With the defaults: 20 rooms, about
    112 000 triangles. Returns (specs, materials)."""
    nx, ny = rooms
    sx, sy, sz = room_size
    specs = []
    door = (1.0, 2.1)
    for ix in range(nx):
        for iy in range(ny):
            x, y = ix * sx, iy * sy
            p = f"R{ix}{iy}_"
            nu, nv = int(round(sx / cell)), int(round(sy / cell))
            specs.append(MeshSpec(p + "Floor", *grid_quad([(x, y, 0), (x + sx, y, 0), (x + sx, y + sy, 0),
                                                           (x, y + sy, 0)], nu, nv), "Floor"))
            specs.append(MeshSpec(p + "Ceiling", *grid_quad([(x, y, sz), (x, y + sy, sz),
                                                             (x + sx, y + sy, sz), (x + sx, y, sz)],
                                                            nv, nu), "Ceiling"))
            # Walls: the room's −x and −y walls (shared with the neighbour there, with a door),
            # and the outer walls on the +x / +y edge of the floor.
            specs.append(_wall_with_door(p + "WallY", (x + sx, y), (x, y), sz, cell,
                                         door if iy > 0 else None, "Wall"))
            specs.append(_wall_with_door(p + "WallX", (x, y), (x, y + sy), sz, cell,
                                         door if ix > 0 else None, "Wall"))
            if iy == ny - 1:
                specs.append(_wall_with_door(p + "WallYOut", (x, y + sy), (x + sx, y + sy), sz, cell,
                                             None, "Wall"))
            if ix == nx - 1:
                specs.append(_wall_with_door(p + "WallXOut", (x + sx, y + sy), (x + sx, y), sz,
                                             cell, None, "Wall"))
            specs += [_translated(s, (0, 0, 0), p + s.name)
                      for s in _furniture(x, y, 4, furniture_detail, shade="globe")]
            specs += [_translated(s, (0, 0, 0), p + s.name)
                      for s in _luminaires(x, y, room_size, sz)]
    return [triangulated(s) for s in specs], OFFICE_MATERIALS
