"""Stress cases: small scenes that each push one thing to an extreme.

Every case either checks a result against something that could fail (a closed form, a white
furnace, symmetry, scale invariance, the same scene without the defect) or expects a clear
:class:`RadiosityError` naming the object or material at fault, the .blend left unchanged. No
output may hold NaN or inf, and every bake has a time and shot limit, so none can hang.

References: shared/docs/reference-data.md — white furnace (closed, uniform Le and ρ: Le/(1−ρ)
everywhere), Howell's C-11 (parallel squares) and B-3 (point under a rectangle's corner).
"""
import math
import time

import bpy
import numpy as np
import pytest

from conftest import blend_hash, corner_radiance
import scenes
from test_ff_methods import howell_b3, howell_c11
from radiosity_baker.core import BakeSettings, Lights, bake_scene
from radiosity_baker.core import demo_scenes as ds
from radiosity_baker.core.errors import InvalidGeometryError, NoLightError
from radiosity_baker.core.scene import POINT
from radiosity_baker.core.demo_scenes import grid_quad
from radiosity_baker.operators.demo import mesh_object, new_material

#: Limits every bake here runs under (none may hang).
LIMITS = dict(max_seconds=30.0, max_shots=5000)
ROOM = (2.0, 2.0, 1.5)
RHO = 0.5


def settings(**changes):
    """The room's element and patch sizes with the limits; ``changes`` override."""
    return BakeSettings(**{"element_size": 0.25, "patch_size": 0.5, **LIMITS, **changes})


def room_specs(resolution=4, lamp=(0.8, 1.1), gap=0.3, half=0.2, size=ROOM):
    """A closed 2 × 2 × 1.5 m room (inward faces, one object per wall) with a square lamp of
    side ``2·half`` facing down ``gap`` under the ceiling (centre ``lamp``; None: no lamp)."""
    sz = size[2]
    walls = ds.room_walls(size)
    specs = [ds.MeshSpec(n, *grid_quad(c, resolution, resolution), "Wall") for n, c in walls.items()]
    if lamp is not None:
        (cx, cy), z = lamp, sz - gap
        v = np.array([(cx - half, cy - half, z), (cx - half, cy + half, z),
                      (cx + half, cy + half, z), (cx + half, cy - half, z)])
        specs.append(ds.MeshSpec("Lamp", v, np.array([[0, 1, 2, 3]]), "Lamp"))
    return specs


def materials(le=10.0, rho=RHO):
    return {"Wall": ((rho,) * 3, (0.0,) * 3), "Lamp": ((0.0,) * 3, (le,) * 3),
            "Black": ((0.0,) * 3, (0.0,) * 3)}


def room_scene(specs=None, le=10.0, lights=Lights()):
    return ds.to_scene(room_specs() if specs is None else specs, materials(le), lights)


def ceiling_lit_specs(flip=(), checker=()):
    """The empty room lit by its whole ceiling (Le = 1). Nothing stands between two walls, so
    the solve casts no shadow ray: no sampling noise, and a changed scene can be compared with it
    tightly. Walls in ``flip`` are reversed, faces of walls in ``checker`` reversed in a
    checkerboard."""
    specs = []
    for s in room_specs(lamp=None):
        f = s.faces.copy()
        if s.name in flip:
            f = f[:, ::-1]
        if s.name in checker:
            i = np.arange(len(f))
            odd = (i + i // 4) % 2 == 0
            f[odd] = f[odd][:, ::-1]
        specs.append(ds.MeshSpec(s.name, s.vertices, f, "Lamp" if s.name == "Ceiling" else "Wall"))
    return specs


def replace_spec(specs, name, vertices, faces):
    return [ds.MeshSpec(s.name, vertices, faces, s.material) if s.name == name else s for s in specs]


def assert_finite(result):
    assert np.isfinite(result.corner_radiance).all()
    assert np.isfinite(result.solution.receiver_radiance).all()
    assert (result.corner_radiance >= 0).all()


def sample(result, name, points):
    """(k,) red radiance at world ``points`` (k, 3) lying on object ``name`` of the baked scene."""
    geo = result.scene.geometry
    faces = np.flatnonzero(geo.face_object == geo.object_names.index(name))
    c = geo.corners()[faces]
    p = np.asarray(points, np.float64)
    owner = np.full(len(p), -1)
    for i0, i1, i2 in ((0, 1, 2), (0, 2, 3)):      # a triangle's 2nd half is degenerate: skipped
        a, e1, e2 = c[:, i0], c[:, i1] - c[:, i0], c[:, i2] - c[:, i0]
        d00, d01, d11 = (np.einsum("fi,fi->f", x, y) for x, y in ((e1, e1), (e1, e2), (e2, e2)))
        den = d00 * d11 - d01 * d01
        rel = p[:, None, :] - a[None]
        d20, d21 = np.einsum("pfi,fi->pf", rel, e1), np.einsum("pfi,fi->pf", rel, e2)
        with np.errstate(divide="ignore", invalid="ignore"):
            v, w = (d11 * d20 - d01 * d21) / den, (d00 * d21 - d01 * d20) / den
        inside = (den > 1e-12 * d00 * d11) & (v >= -1e-9) & (w >= -1e-9) & (v + w <= 1 + 1e-9)
        hit = inside.any(axis=1) & (owner < 0)
        owner[hit] = faces[np.argmax(inside[hit], axis=1)]
    assert (owner >= 0).all(), "a sample point lies on none of the object's faces"
    return result.radiance_at(owner, p)[:, 0]


def grid_points(x0, x1, y0, y1, z, n=7, margin=0.05):
    u = np.linspace(margin, 1 - margin, n)
    xx, yy = np.meshgrid(x0 + u * (x1 - x0), y0 + u * (y1 - y0))
    return np.stack([xx.ravel(), yy.ravel(), np.full(xx.size, z)], axis=1)


def wall_points():
    """Sample points on every wall of :func:`room_specs` (name → (k, 3))."""
    sx, sy, sz = ROOM
    u = np.linspace(0.1, 0.9, 5)
    a, b = np.meshgrid(u, u)
    a, b = a.ravel(), b.ravel()
    zero, one = np.zeros_like(a), np.ones_like(a)
    return {"Floor": np.stack([a * sx, b * sy, zero], 1),
            "Ceiling": np.stack([a * sx, b * sy, one * sz], 1),
            "Front": np.stack([a * sx, zero, b * sz], 1),
            "Back": np.stack([a * sx, one * sy, b * sz], 1),
            "Left": np.stack([zero, a * sy, b * sz], 1),
            "Right": np.stack([one * sx, a * sy, b * sz], 1)}


def wall_error(result, reference, names=None):
    """Largest difference at the wall sample points, relative to the reference's mean there."""
    pts = wall_points()
    names = names or list(pts)
    got = np.concatenate([sample(result, n, pts[n]) for n in names])
    ref = np.concatenate([sample(reference, n, pts[n]) for n in names])
    return float(np.abs(got - ref).max() / ref.mean())


def corners_by_face_vertex(result):
    """Corner radiance ordered by (face, vertex index): independent of each face's winding."""
    geo = result.scene.geometry
    f, k = np.nonzero(geo.faces >= 0)
    order = np.lexsort((geo.faces[f, k], f))
    return result.corner_radiance[f[order], k[order]]


def object_receivers(result, name):
    """(n, 3) radiance of both sides' receivers on object ``name``."""
    geo = result.scene.geometry
    faces = np.flatnonzero(geo.face_object == geo.object_names.index(name))
    cr = result.hierarchy.corner_receiver[faces]
    return result.solution.receiver_radiance[cr[cr >= 0]]


def point_to_rectangle(p, x0, x1, y0, y1, height):
    """Form factor from a point (x, y) facing +z to a parallel rectangle ``height`` above it, by
    superposing four corner cases of Howell's B-3 (signed, so the point may lie outside)."""
    def corner(dx, dy):
        return np.sign(dx) * np.sign(dy) * howell_b3(abs(dx), abs(dy), height)
    x, y = p
    return corner(x1 - x, y1 - y) - corner(x0 - x, y1 - y) - corner(x1 - x, y0 - y) + corner(x0 - x, y0 - y)


@pytest.fixture(scope="module")
def lamp_room():
    """The lamp-lit room at scale 1, emission 1."""
    return bake_scene(room_scene(le=1.0), settings())


@pytest.fixture(scope="module")
def clean_room():
    """The ceiling-lit room: the reference the rooms with defects are compared with."""
    result = bake_scene(room_scene(ceiling_lit_specs(), le=1.0), settings())
    # No shadow rays: only the escape probes (a fixed number per patch) and the narrow-slot
    # probes (five an element) are cast.
    slot_probes = 5 * (result.hierarchy.n_elements // 2)
    assert result.report.rays == result.solution.escape_rays + slot_probes
    return result


# --- 1. emission from 1e-6 to 1e6 -----------------------------------------------------------

def _bulb(power):
    return Lights.concat([dict(names="Bulb", kind=POINT, position=(0.7, 1.2, 1.0),
                               direction=(0.0, 0.0, -1.0), axis_u=(1.0, 0.0, 0.0),
                               axis_v=(0.0, 1.0, 0.0), power=(power,) * 3)])


@pytest.mark.parametrize("source", ["mesh_emitter", "point_light"])
@pytest.mark.parametrize("strength", [1e-6, 1e6])
def test_emission_from_a_millionth_to_a_million_scales_the_result_linearly(source, strength):
    # The light transport is linear: every decision (stop, subdivision, sides) is relative, so a
    # tiny or huge source gives the result of strength 1, times the strength. Bit for bit for
    # powers of 2; otherwise rounding may reorder shots of equal power, which moves the stop at
    # 1 % unshot (measured 1.7e-4 of the brightest corner with the point light; 1e-3).
    def bake(s):
        if source == "mesh_emitter":
            return bake_scene(room_scene(le=s), settings())
        return bake_scene(room_scene(room_specs(lamp=None), lights=_bulb(s)), settings())
    one, scaled = bake(1.0), bake(strength)
    assert_finite(scaled)
    assert np.abs(scaled.corner_radiance / strength - one.corner_radiance).max() <= \
        1e-3 * one.corner_radiance.max()
    assert scaled.report.shots == one.report.shots


# --- 2. scale from 1 mm to 10 km ------------------------------------------------------------

@pytest.mark.parametrize("scale", [1e-3, 1e-1, 1e2, 1e4])
def test_pure_emitter_room_is_scale_free_from_a_millimetre_to_ten_kilometres(scale, lamp_room):
    # Radiance from mesh emitters only is scale-free (form factors are dimensionless) when the
    # element and patch sizes scale with the scene; tolerances are relative to the diagonal.
    specs = [ds.MeshSpec(s.name, s.vertices * scale, s.faces, s.material) for s in room_specs()]
    result = bake_scene(room_scene(specs, le=1.0),
                        settings(element_size=0.25 * scale, patch_size=0.5 * scale))
    assert_finite(result)
    ref = lamp_room.corner_radiance
    # Measured 5e-4 to 8e-4 of the brightest corner (float32 rounding in Embree at each scale).
    assert np.abs(result.corner_radiance - ref).max() <= 3e-3 * ref.max()
    assert result.report.escaped_fraction == pytest.approx(lamp_room.report.escaped_fraction, abs=2e-3)


# --- 3. slivers -----------------------------------------------------------------------------

def test_sliver_triangles_tiling_the_floor_leave_the_room_lit_as_before(clean_room):
    # The floor as four triangles, two of them 2 µm × 2 m slivers (aspect 1e-6) along its edges:
    # the walls and ceiling see the same floor, so they must not change; the floor itself is
    # meshed differently, so it is compared by its mean and, looser, point by point.
    sx, sy, _ = ROOM
    eps = 2e-6
    v = np.array([(0, 0, 0), (eps, 0, 0), (sx, 0, 0), (sx, sy, 0), (0, sy, 0), (sx, sy - eps, 0)])
    f = np.array([[0, 1, 4, -1], [1, 2, 5, -1], [1, 5, 3, -1], [1, 3, 4, -1]])
    result = bake_scene(room_scene(replace_spec(ceiling_lit_specs(), "Floor", v, f), le=1.0), settings())
    assert_finite(result)
    assert wall_error(result, clean_room, ["Ceiling", "Front", "Back", "Left", "Right"]) < 0.01
    pts = wall_points()["Floor"]
    got, ref = sample(result, "Floor", pts), sample(clean_room, "Floor", pts)
    assert got.mean() == pytest.approx(ref.mean(), rel=0.01)
    assert np.abs(got - ref).max() < 0.05 * ref.mean()


def test_needles_and_a_speck_floating_in_the_room_barely_change_its_light(clean_room):
    # Two needle triangles (1.4 m long, 1 µm wide) and a speck whose area is 10× the degenerate
    # threshold hang in the room: finite, lit, and they block (almost) nothing.
    diag = float(np.linalg.norm(ROOM))
    side = math.sqrt(2 * 1e-13) * diag
    needles = np.array([(0.3, 0.3, 0.5), (1.7, 1.7, 0.5), (1.7, 1.7, 0.5 + 1e-6),
                        (0.3, 1.7, 0.8), (1.7, 0.3, 0.8), (1.7 + 1e-6, 0.3, 0.8 + 1e-6)])
    speck = np.array([(1.0, 1.0, 0.7), (1.0 + side, 1.0, 0.7), (1.0, 1.0 + side, 0.7)])
    specs = ceiling_lit_specs() + [
        ds.MeshSpec("Needles", needles, np.array([[0, 1, 2, -1], [3, 4, 5, -1]]), "Wall"),
        ds.MeshSpec("Speck", speck, np.array([[0, 1, 2, -1]]), "Wall")]
    result = bake_scene(room_scene(specs, le=1.0), settings())
    assert_finite(result)
    assert not any("Skipped" in w for w in result.report.warnings)   # not degenerate: kept
    assert result.scene.geometry.n_faces == sum(len(s.faces) for s in specs)
    assert wall_error(result, clean_room) < 0.01
    for name in ("Needles", "Speck"):
        assert object_receivers(result, name).max() > 0, name


def test_zero_area_debris_among_slivers_is_named_or_skipped_leaving_the_room_as_before(clean_room):
    # One object holds two zero-area triangles (a repeated vertex, three collinear points) and a
    # sliver: refused by name, or with skip_degenerate the two are dropped with a warning that
    # counts them, the sliver stays, and the room is lit as without the object.
    v = np.array([(0.5, 0.5, 0.4), (0.9, 0.5, 0.4), (1.3, 0.5, 0.4), (0.5, 0.9, 0.4),
                  (0.5, 1.5, 0.6), (1.5, 1.5, 0.6), (1.5, 1.5 + 2e-6, 0.6)])
    debris = ds.MeshSpec("Debris", v, np.array([[0, 3, 3, -1], [0, 1, 2, -1], [4, 5, 6, -1]]), "Wall")
    scene = room_scene(ceiling_lit_specs() + [debris], le=1.0)
    with pytest.raises(InvalidGeometryError, match=r"Zero-area faces in 'Debris' \(2 faces\)"):
        bake_scene(scene, settings())
    result = bake_scene(scene, settings(skip_degenerate=True))
    assert any("'Debris' (2 faces)" in w for w in result.report.warnings)
    assert result.scene.geometry.n_faces == scene.geometry.n_faces - 2
    assert_finite(result)
    assert wall_error(result, clean_room) < 0.01


def furnace(extra=(), resolution=3):
    """The white furnace: a closed box, every surface (``extra`` too) Le = 1, ρ = 0.5 → 2."""
    return ds.to_scene(ds.closed_box(resolution=resolution) + list(extra),
                       {"Box": ((0.5,) * 3, (1.0,) * 3)})


def test_furnace_holds_on_sliver_triangles_both_sides():
    # Slivers 0.85 m × 1 µm and 0.6 m × 0.6 µm inside the furnace: both their sides show
    # Le/(1−ρ) = 2 like every wall (white furnace, reference-data.md; 0.5 %, measured 0.25 %).
    eps = 1e-6
    v = np.array([(-0.3, -0.3, 0.1), (0.3, 0.3, 0.1), (0.3, 0.3 + eps, 0.1),
                  (-0.3, 0.2, -0.2), (0.3, 0.2, -0.2), (0.3, 0.2, -0.2 + 0.6 * eps)])
    slivers = ds.MeshSpec("Slivers", v, np.array([[0, 1, 2, -1], [3, 4, 5, -1]]), "Box")
    result = bake_scene(furnace([slivers]), BakeSettings(strict=True, **LIMITS))
    corners = result.corner_radiance[result.scene.geometry.faces >= 0]
    assert np.allclose(corners, 2.0, rtol=5e-3), (corners.min(), corners.max())
    assert np.allclose(object_receivers(result, "Slivers"), 2.0, rtol=5e-3)


# --- 4. zero-area faces (the all-zero quad and the collinear triangle are in other files) ------

SHELF = np.array([(0.4, 0.4, 0.3), (1.4, 0.5, 0.3), (1.0, 1.5, 0.3)])
ON_A_LINE = np.array([(0.4, 0.4, 0.3), (0.8, 0.7, 0.3), (1.2, 1.0, 0.3), (1.6, 1.3, 0.3)])


def _shelf(faces, vertices=SHELF):
    return ds.MeshSpec("Shelf", vertices, np.array(faces), "Wall")


@pytest.mark.parametrize("faces, vertices", [([[0, 1, 1, 0]], SHELF),
                                             ([[0, 0, 1, -1]], SHELF),
                                             ([[0, 1, 2, 3]], ON_A_LINE)],
                         ids=["quad_folded_onto_one_edge", "triangle_with_a_repeated_vertex",
                              "quad_with_collinear_corners"])
def test_zero_area_face_names_its_object_or_is_skipped(faces, vertices):
    scene = room_scene(room_specs() + [_shelf(faces, vertices)], le=1.0)
    with pytest.raises(InvalidGeometryError, match=r"Zero-area faces in 'Shelf' \(1 face\)"):
        bake_scene(scene, settings())
    result = bake_scene(scene, settings(skip_degenerate=True))
    assert any("'Shelf' (1 face)" in w for w in result.report.warnings)
    assert_finite(result)


def test_quad_with_one_repeated_vertex_is_lit_like_its_triangle():
    # (a, b, b, c) has the area of the triangle (a, b, c): a face, not a defect. Its corners must
    # show the triangle's light (the repeated corner twice); measured within 4e-4, in the
    # ceiling-lit room (the lamp room's shadow-ray noise would hide a difference of a few %).
    tri = bake_scene(room_scene(ceiling_lit_specs() + [_shelf([[0, 1, 2, -1]])]), settings())
    quad = bake_scene(room_scene(ceiling_lit_specs() + [_shelf([[0, 1, 1, 2]])]), settings())
    assert_finite(quad)
    t = tri.corner_radiance[-1, :3, 0]
    q = quad.corner_radiance[-1, [0, 1, 3], 0]
    assert np.allclose(q, t, rtol=5e-3), (q, t)
    assert quad.corner_radiance[-1, 2, 0] == pytest.approx(t[1], rel=5e-3)


# --- 5. z-fighting --------------------------------------------------------------------------

@pytest.mark.parametrize("flipped", [False, True], ids=["same_winding", "flipped_copy"])
def test_floor_duplicated_in_place_is_lit_like_a_single_floor(clean_room, flipped):
    # The same floor twice (a common modelling slip), also as a copy with reversed winding: both
    # copies must look like the single floor (AUTO shows the lit side), the room must not get
    # the floor's reflection twice, and the bake says what it did, naming the objects.
    floor = ceiling_lit_specs()[0]
    faces = floor.faces[:, ::-1] if flipped else floor.faces
    specs = ceiling_lit_specs() + [ds.MeshSpec("Floor2", floor.vertices, faces, "Wall")]
    result = bake_scene(room_scene(specs, le=1.0), settings())
    assert_finite(result)
    assert any("coincide" in w and "'Floor2' on 'Floor'" in w for w in result.report.warnings)
    pts = wall_points()["Floor"]
    ref = sample(clean_room, "Floor", pts)
    for name in ("Floor", "Floor2"):
        error = np.abs(sample(result, name, pts) - ref).max() / ref.mean()
        assert error < 0.02, (name, error)
    assert wall_error(result, clean_room, ["Ceiling", "Front", "Back", "Left", "Right"]) < 0.02


def test_furnace_holds_with_its_floor_duplicated_in_place():
    # White furnace with the bottom face twice: every surface still sees surfaces at
    # Le/(1−ρ) = 2 all round, whatever is duplicated (reference-data.md; 1.5 %).
    box = ds.closed_box(resolution=3)
    twin = ds.MeshSpec("Bottom2", box[0].vertices, box[0].faces, "Box")
    result = bake_scene(furnace([twin]), BakeSettings(**LIMITS))
    assert_finite(result)
    corners = result.corner_radiance[result.scene.geometry.faces >= 0]
    assert np.allclose(corners, 2.0, rtol=0.015), (corners.min(), corners.max())


# --- 6. interpenetrating objects ------------------------------------------------------------

def two_rooms(box=True, resolution=4):
    """A lit room (x ∈ [0, 2], lamp inside) and a dark one (x ∈ [2, 4]) sharing the partition
    x = 2; with ``box``, a closed 0.6 m box (outward faces) pushed half through the partition."""
    sz = ROOM[2]

    def wall(name, c):
        return ds.MeshSpec(name, *grid_quad(c, resolution, resolution), "Wall")
    specs = []
    for tag, x0, x1 in (("Lit", 0, 2), ("Dark", 2, 4)):
        specs += [wall(tag + "Floor", [(x0, 0, 0), (x1, 0, 0), (x1, 2, 0), (x0, 2, 0)]),
                  wall(tag + "Ceiling", [(x0, 0, sz), (x0, 2, sz), (x1, 2, sz), (x1, 0, sz)]),
                  wall(tag + "Front", [(x0, 0, 0), (x0, 0, sz), (x1, 0, sz), (x1, 0, 0)]),
                  wall(tag + "Back", [(x0, 2, 0), (x1, 2, 0), (x1, 2, sz), (x0, 2, sz)])]
    specs += [wall("LitLeft", [(0, 0, 0), (0, 2, 0), (0, 2, sz), (0, 0, sz)]),
              wall("DarkRight", [(4, 0, 0), (4, 0, sz), (4, 2, sz), (4, 2, 0)]),
              wall("Partition", [(2, 0, 0), (2, 0, sz), (2, 2, sz), (2, 2, 0)])]
    specs += [s for s in room_specs(lamp=(1.0, 1.0)) if s.name == "Lamp"]
    if box:
        centre = np.array([2.0, 1.0, 0.5])
        for s in ds.closed_box((0.6, 0.6, 0.6), resolution=3, material="Wall"):
            specs.append(ds.MeshSpec("Box" + s.name, s.vertices + centre, s.faces[:, ::-1], "Wall"))
    return specs


def test_box_through_a_wall_leaks_no_light_into_the_dark_room():
    # The box's faces cross the partition: their elements straddle it, lit corners on one side
    # and dark ones on the other. Nothing in the dark room sees the lamp, so it must stay dark:
    # every corner under 5 % of the lit room's mean, the mean and the box's face wholly in the
    # dark room under 1 % (measured, progressive solver: 1.2 % and 0.07 %, the face 0;
    # Gauss-Seidel: 1.6 %, 0.42 %, the face 0.4 %). The rest is a seam leak: a receiver at the
    # foot of the partition, inset into its own wall, is seen through the crack.
    result = bake_scene(ds.to_scene(two_rooms(), materials()), settings())
    assert_finite(result)
    geo = result.scene.geometry

    def corners(pred):
        objs = [k for k, n in enumerate(geo.object_names) if pred(n)]
        sel = np.isin(geo.face_object, objs)
        return result.corner_radiance[sel][geo.faces[sel] >= 0][:, 0]
    lit = corners(lambda n: n.startswith("Lit") and n != "LitCeiling").mean()
    dark = corners(lambda n: n.startswith("Dark"))
    assert lit > 0.05
    assert dark.max() < 0.05 * lit and dark.mean() < 0.01 * lit, (dark.max() / lit, dark.mean() / lit)
    assert corners(lambda n: n == "BoxRight").max() < 0.01 * lit


def _cube(name, centre, side):
    return [ds.MeshSpec(name + s.name, s.vertices + centre, s.faces[:, ::-1], "Box")
            for s in ds.closed_box((side,) * 3, resolution=2, material="Box")]


INTERPENETRATING = _cube("A", np.array([-0.1, 0.0, 0.0]), 0.3) + _cube("B", np.array([0.1, 0.05, 0.05]), 0.3)
# Three quads on one edge: two in the plane y = 0, one leaving it at 90° (a "T").
T_OF_THREE = [ds.MeshSpec("Tee", np.array([(-0.2, 0, -0.2), (0.2, 0, -0.2), (0.2, 0, 0.0), (-0.2, 0, 0.0),
                                           (-0.2, 0, 0.2), (0.2, 0, 0.2), (-0.2, 0.2, 0.0), (0.2, 0.2, 0.0)]),
                          np.array([[0, 1, 2, 3], [3, 2, 5, 4], [2, 3, 6, 7]]), "Box")]


@pytest.mark.parametrize("name, extra, rtol, rtol_inside", [
    ("interpenetrating_cubes", INTERPENETRATING, 0.02, 0.04),
    ("t_of_three_quads_on_one_edge", T_OF_THREE, 0.01, 0.01)])
def test_furnace_holds_around_overlapping_and_non_manifold_geometry(name, extra, rtol, rtol_inside):
    # White furnace (reference-data.md): two cubes through each other (each one's faces run
    # inside the other) or a non-manifold T: every shown corner Le/(1−ρ) = 2 (2 %, the wedge
    # test's bound; the T measured 0.6 %), and both sides of the inner objects too — for the
    # cubes that includes the pockets enclosed inside them, whose receivers next to the unmeshed
    # intersection lines come out low (progressive: 3.4 %): 4 % catches a leak, not that.
    result = bake_scene(furnace(extra), BakeSettings(**LIMITS))
    assert_finite(result)
    assert result.report.unshot_fraction <= 0.01            # converged, not stopped at a limit
    corners = result.corner_radiance[result.scene.geometry.faces >= 0]
    assert np.allclose(corners, 2.0, rtol=rtol), (corners.min(), corners.max())
    inner = np.concatenate([object_receivers(result, s.name) for s in extra])
    assert np.allclose(inner, 2.0, rtol=rtol_inside), (inner.min(), inner.max())


@pytest.mark.parametrize("name, extra", [("interpenetrating_cubes", INTERPENETRATING),
                                         ("t_of_three_quads_on_one_edge", T_OF_THREE)])
def test_strict_invariants_hold_in_the_furnace_around(name, extra):
    # The same furnaces in strict mode (the solver asserts inside): no receiver's form factors
    # may sum above 1 + Tolerances.row_sum_slack (measured 1.037–1.062 around interpenetrating
    # cubes, with four orders of shooting equal patches),
    # no negative or non-finite light. Progressive solver: the one that checks the row sums.
    result = bake_scene(furnace(extra), BakeSettings(strict=True, solver="PROGRESSIVE", **LIMITS))
    assert_finite(result)


@pytest.mark.parametrize("solver, max_shots", [("PROGRESSIVE", 16), ("PROGRESSIVE", 256),
                                               ("GAUSS_SEIDEL", 1), ("JACOBI", 1)])
def test_furnace_stopped_early_still_shows_the_furnace_value_on_average(solver, max_shots):
    # Stopped long before convergence (16 or 256 of 432 patches shot; one sweep), the ambient
    # term (Cohen et al. 1988) stands in for the light not computed yet. In a furnace it is exact
    # on average — every surface sees the same mean radiance — so the area-weighted mean corner
    # is Le/(1−ρ) = 2 (2 %); corner by corner the error stays within the report's bound.
    result = bake_scene(furnace(), BakeSettings(solver=solver, max_shots=max_shots, max_seconds=30.0))
    assert_finite(result)
    assert result.report.solver == solver
    assert any("Stopped at the shot/time limit" in w for w in result.report.warnings)
    h = result.hierarchy
    E0 = h.n_elements // 2
    element = result.solution.receiver_radiance[h.element_vertices[:E0]].mean(axis=1)[:, 0]
    mean = float((h.element_area[:E0] * element).sum() / h.element_area[:E0].sum())
    assert mean == pytest.approx(2.0, rel=0.02)
    corners = result.corner_radiance[result.scene.geometry.faces >= 0][:, 0]
    assert np.abs(corners / 2.0 - 1).max() <= result.report.error_estimate


# --- 7. flipped and mixed normals -----------------------------------------------------------

@pytest.mark.parametrize("flip, checker", [(("Floor", "Left"), ()),
                                           (("Floor", "Front", "Back", "Left", "Right", "Ceiling"), ()),
                                           ((), ("Floor", "Back"))],
                         ids=["floor_and_left_flipped", "all_six_flipped", "mixed_winding_in_one_mesh"])
def test_flipped_and_mixed_normals_give_the_light_of_the_consistent_room(flip, checker):
    # Surfaces have two sides; a face's winding only says which side Cycles shows. AUTO shows the
    # lit side, so every corner must match the consistent room (1 %; measured 0.3 %, the stop
    # at 1 % unshot picks shots in a slightly different order). FRONT, Cycles' convention, shows
    # the flipped faces' outer, unlit side.
    reference = bake_scene(room_scene(ceiling_lit_specs(), le=1.0), settings())
    result = bake_scene(room_scene(ceiling_lit_specs(flip, checker), le=1.0), settings())
    assert_finite(result)
    ref = corners_by_face_vertex(reference)
    assert np.abs(corners_by_face_vertex(result) - ref).max() < 0.01 * ref.mean()
    front = bake_scene(room_scene(ceiling_lit_specs(flip, checker), le=1.0), settings(side_output="FRONT"))
    geo = front.scene.geometry
    reflectors = np.flatnonzero(geo.face_material == front.scene.materials.names.index("Wall"))
    flipped = reflectors[result.face_side[reflectors] == 1]
    assert len(flipped) > 0
    assert front.corner_radiance[flipped].max() == 0.0


# --- 9. open scenes -------------------------------------------------------------------------

def _plates(rho):
    emitter = ds.MeshSpec("Emitter", np.array([(0, 0, 1), (0, 1, 1), (1, 1, 1), (1, 0, 1)], float),
                          np.array([[0, 1, 2, 3]]), "Lamp")
    receiver = ds.MeshSpec("Receiver", *grid_quad([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], 4, 4),
                           "Wall")
    return ds.to_scene([emitter, receiver], materials(le=1.0, rho=rho))


@pytest.mark.parametrize("rho", [0.0, 0.5])
def test_parallel_squares_lose_the_closed_form_share_of_the_power(rho):
    # A unit emitter (both sides, ρ = 0) 1 m above a unit receiver (ρ), nothing else: the
    # receiver takes F = C-11(1, 1, 1) = 0.199825 of the lower side's half of the power, reflects
    # ρ of it, and F of that returns to the black emitter. Escaped: 1 − F/2 + ρF(1 − F)/2
    # (measured within 2e-4).
    F = howell_c11(1.0, 1.0, 1.0)
    result = bake_scene(_plates(rho), settings(element_size=0.1, patch_size=0.2))
    assert_finite(result)
    assert result.report.escaped_fraction == pytest.approx(1 - F / 2 + rho * F * (1 - F) / 2, abs=2e-3)


def test_lone_emitter_loses_all_its_power_and_shows_its_emission():
    emitter = ds.MeshSpec("Emitter", np.array([(0, 0, 1), (0, 1, 1), (1, 1, 1), (1, 0, 1)], float),
                          np.array([[0, 1, 2, 3]]), "Lamp")
    result = bake_scene(ds.to_scene([emitter], materials(le=3.0)), settings())
    assert result.report.escaped_fraction == pytest.approx(1.0, abs=1e-9)
    assert np.allclose(result.corner_radiance[0], 3.0)


def test_open_top_box_loses_more_light_and_is_darker_than_the_closed_one():
    closed = bake_scene(room_scene(room_specs(lamp=(1.0, 1.0))), settings())
    specs = [s for s in room_specs(lamp=(1.0, 1.0)) if s.name != "Ceiling"]
    opened = bake_scene(room_scene(specs), settings())
    assert_finite(opened)
    # Closed: nothing escapes but the estimate's error (measured 1 %). Open: the lamp's upper
    # side and much of the walls' light leave through the top (measured 57 %).
    assert closed.report.escaped_fraction < 0.02
    assert opened.report.escaped_fraction > 0.3
    pts = wall_points()
    for name in ("Floor", "Front", "Left"):
        assert sample(opened, name, pts[name]).mean() < 0.9 * sample(closed, name, pts[name]).mean()


def test_closed_room_with_a_lamp_just_under_the_ceiling_reports_almost_no_escape():
    # A lamp 5 cm under the ceiling of a closed room: its upper side lights a small hot spot
    # on the ceiling, but nothing can leave the room.
    result = bake_scene(room_scene(room_specs(lamp=(1.0, 1.0), gap=0.05)), settings())
    assert_finite(result)
    assert result.report.escaped_fraction < 0.02


# --- 10. nothing emits ----------------------------------------------------------------------

def test_unused_emissive_material_and_a_dark_light_are_refused():
    # The material table holds an emitter no face uses, and the one light has power 0.
    with pytest.raises(NoLightError, match="Nothing emits light"):
        bake_scene(room_scene(room_specs(lamp=None), lights=_bulb(0.0)), settings())


def test_emitters_that_are_all_degenerate_are_refused_after_skipping():
    # The only emitter is a zero-area face: skipped, nothing is left to emit.
    specs = room_specs(lamp=None) + [ds.MeshSpec("Lamp", np.zeros((3, 3)), np.array([[0, 1, 2, -1]]), "Lamp")]
    scene = room_scene(specs)
    with pytest.raises(InvalidGeometryError, match="'Lamp'"):
        bake_scene(scene, settings())
    with pytest.raises(NoLightError, match="Nothing emits light"):
        bake_scene(scene, settings(skip_degenerate=True))


# --- 11. a huge emitter ---------------------------------------------------------------------

def _under_the_sky(side, shade=False):
    sky = ds.MeshSpec("Sky", np.array([(-side / 2, -side / 2, 1), (-side / 2, side / 2, 1),
                                       (side / 2, side / 2, 1), (side / 2, -side / 2, 1)]),
                      np.array([[0, 1, 2, 3]]), "Lamp")
    floor = ds.MeshSpec("Floor", *grid_quad([(-0.5, -0.5, 0), (0.5, -0.5, 0), (0.5, 0.5, 0),
                                             (-0.5, 0.5, 0)], 4, 4), "Wall")
    specs = [sky, floor]
    if shade:
        specs.append(ds.MeshSpec("Shade", np.array([(-0.1, -0.1, 0.25), (-0.1, 0.1, 0.25),
                                                    (0.1, 0.1, 0.25), (0.1, -0.1, 0.25)]),
                                 np.array([[0, 1, 2, 3]]), "Black"))
    return ds.to_scene(specs, materials(le=1.0))


def _floor_vertices(result):
    geo = result.scene.geometry
    sel = np.flatnonzero(geo.face_object == geo.object_names.index("Floor"))
    return geo.vertices[geo.faces[sel]], result.corner_radiance[sel, :, 0]


def test_emitter_1e4_times_the_floor_lights_it_like_the_closed_form():
    # A 10 km square emitter 1 m above a 1 m floor, automatic sizes (elements of 700 m, so the
    # floor is its 16 input faces): every floor corner shows ρ·Le·F, F from Howell's B-3
    # (≈ 1: the emitter fills the hemisphere); 1e-4.
    result = bake_scene(_under_the_sky(1e4), BakeSettings(**LIMITS))
    assert_finite(result)
    points, got = _floor_vertices(result)
    want = np.array([[RHO * point_to_rectangle(p[:2], -5e3, 5e3, -5e3, 5e3, 1.0) for p in face]
                     for face in points])
    assert np.allclose(got, want, rtol=1e-4)


def test_huge_emitter_keeps_the_shadow_of_a_small_occluder():
    # A black 0.2 m square 0.25 m above the floor's centre hides part of a 100 m emitter from
    # the floor: each corner shows ρ·Le·(F_emitter − F_shade) (B-3 superposed; measured 2.01 %,
    # the visibility sampling of 7 m sky elements; 2.5 %).
    side = 1e2
    result = bake_scene(_under_the_sky(side, shade=True), BakeSettings(**LIMITS))
    assert_finite(result)
    assert not any("ray offset" in w for w in result.report.warnings)
    points, got = _floor_vertices(result)
    h = side / 2
    want = np.array([[RHO * (point_to_rectangle(p[:2], -h, h, -h, h, 1.0)
                             - point_to_rectangle(p[:2], -0.1, 0.1, -0.1, 0.1, 0.25))
                      for p in face] for face in points])
    assert np.allclose(got, want, rtol=0.025), np.abs(got / want - 1).max()


def test_emitter_too_big_for_a_small_occluder_says_so_by_name():
    # At 10 km the ray offset (2e-5 × the diagonal, 0.28 m) exceeds the shade's height above
    # the floor, so its shadow cannot be resolved: the bake says so, naming the small objects,
    # and still writes finite values.
    result = bake_scene(_under_the_sky(1e4, shade=True), BakeSettings(**LIMITS))
    assert_finite(result)
    warning = [w for w in result.report.warnings if "ray offset" in w]
    assert warning and "'Shade'" in warning[0] and "'Floor'" in warning[0]


def test_ceiling_sized_emitter_as_one_patch_matches_the_closed_form_at_every_floor_corner():
    # A 2 m square emitting ceiling 1 m above a 2 m floor of 256 elements; patch size 10 m makes
    # the ceiling a single patch. Black ceiling, no walls: each floor corner shows ρ·Le·F with F
    # from B-3 superposed (measured 4e-4; 2e-3).
    ceiling = ds.MeshSpec("Ceiling", np.array([(0, 0, 1), (0, 2, 1), (2, 2, 1), (2, 0, 1)], float),
                          np.array([[0, 1, 2, 3]]), "Lamp")
    floor = ds.MeshSpec("Floor", *grid_quad([(0, 0, 0), (2, 0, 0), (2, 2, 0), (0, 2, 0)], 8, 8), "Wall")
    result = bake_scene(ds.to_scene([ceiling, floor], materials(le=1.0)),
                        settings(element_size=0.125, patch_size=10.0))
    assert_finite(result)
    geo = result.scene.geometry
    assert (result.hierarchy.grid.patch_face == 0).sum() == 1      # the ceiling is one patch
    points, got = _floor_vertices(result)
    want = np.array([[RHO * point_to_rectangle(p[:2], 0, 2, 0, 2, 1.0) for p in face] for face in points])
    assert np.allclose(got, want, rtol=2e-3)
    assert geo.n_faces == 65


# --- 14. a hundred thousand elements ----------------------------------------------------------

def _fine_room(lamp_half):
    """The room with one face per wall and a small lamp at (1, 1, 1.45)."""
    return room_scene(room_specs(resolution=1, lamp=(1.0, 1.0), gap=0.05, half=lamp_half), le=1e4)


FINE = 2.0 / 144   # 144 × 144 elements on the floor: 103 680 in the room, per side


def test_hundred_thousand_elements_first_shot_matches_the_closed_form():
    # 103 680 elements (per side) and one shot, the lamp's: no ambient term, so every floor
    # point shows ρ·Le·F(point → 1 cm lamp) exactly (B-3 superposed; measured 2e-5; 1e-3).
    t0 = time.perf_counter()
    # Progressive shooting (AUTO would ray-gather a scene this size): the test is its first shot.
    result = bake_scene(_fine_room(0.005), BakeSettings(element_size=FINE, patch_size=0.5,
                                                        max_shots=1, ambient=False, max_seconds=60,
                                                        solver="PROGRESSIVE"))
    seconds = time.perf_counter() - t0
    print(f"100k elements, first shot: {seconds:.1f} s, {result.report.summary()}")
    assert result.hierarchy.n_elements // 2 >= 100_000
    assert_finite(result)
    pts = np.array([(1.0, 1.0, 0.0), (0.3, 0.4, 0.0), (1.9, 1.5, 0.0), (0.05, 0.05, 0.0)])
    want = np.array([RHO * 1e4 * point_to_rectangle(p[:2], 0.995, 1.005, 0.995, 1.005, 1.45) for p in pts])
    assert np.allclose(sample(result, "Floor", pts), want, rtol=1e-3)
    assert any("Stopped at the shot/time limit" in w for w in result.report.warnings)


def test_hundred_thousand_element_furnace_stops_at_its_time_limit_with_the_furnace_value():
    # A 1 m furnace cube of 130 × 130 elements per face (101 400 per side) in 50 700 patches:
    # far too many shots to converge, so the solve must stop at max_seconds (checked between
    # steps: one step may overrun it; the 60 s bound only catches a hang), warn, and let the
    # ambient term stand in for the rest: every corner Le/(1−ρ) = 2 (white furnace; 5 %).
    limit = 5.0
    t0 = time.perf_counter()
    result = bake_scene(furnace(resolution=1), BakeSettings(element_size=1 / 130, patch_size=1 / 65,
                                                             max_seconds=limit, max_shots=100_000,
                                                             solver="PROGRESSIVE"))
    seconds = time.perf_counter() - t0
    print(f"100k-element furnace, time limit {limit} s: {seconds:.1f} s, {result.report.summary()}")
    assert result.hierarchy.n_elements // 2 >= 100_000
    assert_finite(result)
    assert any("Stopped at the shot/time limit" in w for w in result.report.warnings)
    assert seconds < limit + 60
    assert result.report.solver == "PROGRESSIVE"        # the full matrix would not fit
    corners = result.corner_radiance[result.scene.geometry.faces >= 0]
    assert np.allclose(corners, 2.0, rtol=0.05), (corners.min(), corners.max())


# --- Blender side: 4, 8, 10, 12, 13 -----------------------------------------------------------

BLENDER_LIMITS = dict(max_seconds=30.0, max_shots=5000)


def _blender_lit_room(resolution=3):
    objects = scenes.room(resolution=resolution)
    scenes.add_light("POINT", (1.0, 1.0, 1.0), energy=50.0)
    return objects


def _bake_refused(error, match, **options):
    """Bake, expect ``error`` matching ``match``, and check that nothing was written."""
    import radiosity_baker
    bpy.context.view_layer.update()
    before = blend_hash()
    with pytest.raises(error, match=match):
        radiosity_baker.bake(**BLENDER_LIMITS, **options)
    assert blend_hash() == before


def test_numerically_collinear_quad_from_blender_names_its_object_or_is_skipped(fresh_blend):
    # Four collinear points stored in float32 are a few roundoffs off their line: still a
    # zero-area face, named (or skipped with a warning), the file unchanged on refusal.
    import radiosity_baker
    _blender_lit_room()
    scenes.raw_mesh("Line", [(0.2, 0.2, 0.3), (0.4, 0.3, 0.3), (0.6, 0.4, 0.3), (0.8, 0.5, 0.3)],
                    [(0, 1, 2, 3)], new_material("L", (0.5,) * 3))
    _bake_refused(InvalidGeometryError, r"Zero-area faces in 'Line' \(1 face\)")
    report = radiosity_baker.bake(skip_degenerate=True, **BLENDER_LIMITS)
    assert any("'Line'" in w for w in report.warnings)
    assert "Floor" in report.objects


def test_triangle_with_a_repeated_vertex_from_blender_names_its_object(fresh_blend):
    _blender_lit_room()
    scenes.raw_mesh("Pinched", [(0.2, 0.2, 0.3), (0.6, 0.2, 0.3), (0.6, 0.6, 0.3)], [(0, 1, 1)],
                    new_material("P", (0.5,) * 3))
    _bake_refused(InvalidGeometryError, r"Zero-area faces in 'Pinched'")


def _tee(loose):
    """Three quads on one edge (non-manifold); with ``loose``, loose vertices and edges too."""
    v = [(0.5, 0.5, 0.2), (1.5, 0.5, 0.2), (1.5, 0.5, 0.6), (0.5, 0.5, 0.6), (1.5, 0.5, 1.0),
         (0.5, 0.5, 1.0), (1.5, 0.9, 0.6), (0.5, 0.9, 0.6)]
    edges = []
    if loose:
        v += [(50.0, 50.0, 50.0), (1.2, 1.5, 0.5), (1.4, 1.6, 0.7)]   # far away: not part of the size
        edges = [(9, 10)]
    return scenes.raw_mesh("Tee", v, [(0, 1, 2, 3), (3, 2, 4, 5), (2, 3, 7, 6)],
                           new_material("Tee", (0.5,) * 3), edges)


def test_non_manifold_mesh_with_loose_edges_and_vertices_is_lit_like_without_them(fresh_blend):
    # A "T" (an edge shared by three quads) bakes finite; loose vertices (one 50 m away) and a
    # loose edge in the same mesh change nothing: same corners to float32.
    import radiosity_baker
    _blender_lit_room()
    _tee(loose=False)
    radiosity_baker.bake(element_size=0.25, **BLENDER_LIMITS)
    plain = corner_radiance(bpy.data.objects["Tee"])
    bpy.ops.wm.read_factory_settings(use_empty=True)
    _blender_lit_room()
    tee = _tee(loose=True)
    assert len(tee.data.vertices) == 11 and len(tee.data.edges) > 10
    report = radiosity_baker.bake(element_size=0.25, **BLENDER_LIMITS)
    assert "Tee" in report.objects
    values = corner_radiance(tee)
    assert np.isfinite(values).all() and values.min() > 0
    assert np.allclose(values, plain, rtol=1e-6)


def test_zero_energy_light_black_emission_and_a_hidden_lamp_are_a_clear_error(fresh_blend):
    # A light of power 0, an Emission of strength 5 but black colour, and a real emitter hidden
    # from the render: nothing emits.
    scenes.room(resolution=2)
    scenes.add_light("POINT", (1.0, 1.0, 1.0), energy=0.0)
    black = new_material("BlackGlow", (0.5,) * 3, emission=(1.0, 1.0, 1.0), strength=5.0)
    black.node_tree.nodes["Emission"].inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    mesh_object("Glow", *grid_quad([(0.5, 0.5, 0.5), (0.8, 0.5, 0.5), (0.8, 0.8, 0.5), (0.5, 0.8, 0.5)],
                                   1, 1), black)
    lamp = mesh_object("Lamp", *grid_quad([(0.9, 0.9, 1.4), (0.9, 1.1, 1.4), (1.1, 1.1, 1.4),
                                           (1.1, 0.9, 1.4)], 1, 1),
                       new_material("Light", (0.0,) * 3, emission=(1.0, 1.0, 1.0), strength=10.0))
    lamp.hide_render = True
    _bake_refused(NoLightError, "Nothing emits light")


def _squashed(scale):
    """A vertical 0.4 m square at x = 0.5 (object origin at the world's), scaled."""
    obj = mesh_object("Squashed", *grid_quad([(0.5, 0.5, 0.2), (0.5, 0.9, 0.2), (0.5, 0.9, 0.6),
                                              (0.5, 0.5, 0.6)], 2, 2), new_material("S", (0.5,) * 3))
    obj.scale = scale
    return obj


@pytest.mark.parametrize("scale", [(0.0, 0.0, 0.0), (1.0, 1.0, 0.0)], ids=["all_zero", "flattened_z"])
def test_object_scaled_to_zero_names_it_or_is_skipped_and_leaves_the_file(fresh_blend, scale):
    import radiosity_baker
    _blender_lit_room()
    _squashed(scale)
    _bake_refused(InvalidGeometryError, r"Zero-area faces in 'Squashed' \(4 faces\)")
    report = radiosity_baker.bake(skip_degenerate=True, **BLENDER_LIMITS)
    assert any("'Squashed' (4 faces)" in w for w in report.warnings)
    floor = bpy.data.objects["Floor"]
    assert np.isfinite(corner_radiance(floor)).all() and corner_radiance(floor).max() > 0


@pytest.mark.parametrize("scale", [(-1.0, 1.0, 1.0), (-1.0, -1.0, -1.0)], ids=["mirror_x", "mirror_xyz"])
def test_mirrored_room_is_lit_like_the_unmirrored_one(fresh_blend, scale):
    # Every wall of the room mirrored onto the room's own place by a negative scale, the light
    # mirrored with it: each mesh then holds the same light at the same corners as the unmirrored
    # room (1 % of the mean; measured 0.2 %), also in FRONT mode — the exporter restores the
    # winding that a mirroring transform reverses, so the front side still faces the room.
    # (test_blender_bake's ngon test covers one mirrored floor under a sun.)
    import radiosity_baker
    light = np.array([0.6, 0.8, 1.0])
    objects = scenes.room(resolution=2)
    scenes.add_light("POINT", tuple(light), energy=50.0)
    radiosity_baker.bake(**BLENDER_LIMITS)
    plain = {o.name: corner_radiance(o) for o in objects}
    mean = np.mean([v.mean() for v in plain.values()])
    bpy.ops.wm.read_factory_settings(use_empty=True)
    objects = scenes.room(resolution=2)
    s = np.array(scale)
    offset = np.where(s < 0, np.array(ROOM), 0.0)
    for o in objects:
        o.scale = scale
        o.location = tuple(offset)
    scenes.add_light("POINT", tuple(np.where(s < 0, offset - light, light)), energy=50.0)
    bpy.context.view_layer.update()
    for side in ("AUTO", "FRONT"):
        radiosity_baker.bake(side_output=side, **BLENDER_LIMITS)
        for o in objects:
            assert np.abs(corner_radiance(o) - plain[o.name]).max() < 0.01 * mean, (side, o.name)


def _broken_square():
    return mesh_object("Broken", *grid_quad([(0.2, 0.2, 0.2), (0.4, 0.2, 0.2), (0.4, 0.4, 0.2),
                                             (0.2, 0.4, 0.2)], 1, 1), new_material("B", (0.5,) * 3))


def test_infinite_vertex_names_the_object_and_leaves_the_file(fresh_blend):
    # Blender stores an infinite coordinate as FLT_MAX (3.4e38): refused like inf, by name.
    _blender_lit_room()
    _broken_square().data.vertices[0].co.z = float("inf")
    _bake_refused(InvalidGeometryError, "'Broken'.*NaN or infinite")


def test_infinite_vertex_in_the_core_names_the_object():
    broken = np.array([(0.2, 0.2, 0.2), (0.4, 0.2, np.inf), (0.4, 0.4, 0.2)])
    specs = room_specs() + [ds.MeshSpec("Broken", broken, np.array([[0, 1, 2, -1]]), "Wall")]
    with pytest.raises(InvalidGeometryError, match=r"Object\(s\) 'Broken' have vertices with NaN"):
        bake_scene(room_scene(specs), settings())


NAN, INF = float("nan"), float("inf")


@pytest.mark.parametrize("prop, value", [("location", (NAN, 0.0, 0.0)), ("location", (INF, 0.0, 0.0)),
                                         ("scale", (INF, 1.0, 1.0)), ("rotation_euler", (NAN, 0.0, 0.0))],
                         ids=["nan_location", "inf_location", "inf_scale", "nan_rotation"])
def test_nan_or_infinite_transform_names_the_object_and_leaves_the_file(fresh_blend, prop, value):
    _blender_lit_room()
    setattr(_broken_square(), prop, value)
    _bake_refused(InvalidGeometryError, r"Object\(s\) 'Broken' have vertices with NaN or infinite")


@pytest.mark.parametrize("prop, value", [("location", (NAN, 1.0, 1.0)), ("rotation_euler", (NAN, 0.0, 0.0)),
                                         ("scale", (INF, 1.0, 1.0))],
                         ids=["nan_location", "nan_rotation", "inf_scale"])
def test_nan_or_infinite_light_transform_names_the_light_and_leaves_the_file(fresh_blend, prop, value):
    _blender_lit_room()
    panel = scenes.add_light("AREA", (1.0, 1.0, 1.2), energy=20.0)
    panel.name = "Panel"
    setattr(panel, prop, value)
    _bake_refused(InvalidGeometryError, r"Light\(s\) 'Panel' have a NaN or infinite")
