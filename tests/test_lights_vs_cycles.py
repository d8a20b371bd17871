"""Every Blender light type lighting a small room agrees with Cycles (direct + indirect).

Reference: a Cycles COMBINED bake of the same scene (tests/cycles_oracle.py), 128 samples per
texel, 10 texels per corner; its own noise is printed (two seeds) and stays far below the 5 %
tolerance the engine issue sets.
"""
import math

import numpy as np
import pytest

from conftest import corner_radiance, luminance, relative_rmse
import cycles_oracle
import scenes

pytestmark = pytest.mark.cycles

CASES = {
    "point": dict(kind="POINT", location=(0.7, 1.1, 1.0), energy=60.0, shadow_soft_size=0.0),
    "point_soft": dict(kind="POINT", location=(1.2, 0.8, 1.1), energy=60.0, shadow_soft_size=0.15),
    "spot": dict(kind="SPOT", location=(1.0, 1.0, 1.4), energy=120.0, spot_size=math.radians(70),
                 spot_blend=0.3, shadow_soft_size=0.0),
    "area_square": dict(kind="AREA", location=(1.0, 1.0, 1.45), energy=80.0, size=0.5),
    "area_rectangle": dict(kind="AREA", location=(0.8, 1.2, 1.45), energy=80.0, shape="RECTANGLE",
                           size=0.8, size_y=0.3),
    "area_disk": dict(kind="AREA", location=(1.0, 1.0, 1.45), energy=80.0, shape="DISK", size=0.5),
    "area_ellipse": dict(kind="AREA", location=(1.1, 0.9, 1.45), energy=80.0, shape="ELLIPSE",
                         size=0.7, size_y=0.3),
    "sun_window": dict(kind="SUN", location=(1.0, 1.0, 3.0), rotation=(math.radians(20), 0.0, 0.3),
                       energy=3.0, angle=0.0),
}


@pytest.mark.parametrize("case", list(CASES))
def test_light_type_matches_cycles(fresh_blend, case):
    import radiosity_baker

    spec = dict(CASES[case])
    window = (0.6, 1.4, 0.6, 1.4) if case.startswith("sun") else None
    objects = scenes.room(window=window)
    kind = spec.pop("kind")
    location = spec.pop("location")
    rotation = spec.pop("rotation", (0.0, 0.0, 0.0))
    scenes.add_light(kind, location, rotation, **spec)
    report = radiosity_baker.bake()
    ours = np.concatenate([corner_radiance(o) for o in objects])
    # A sun through a window lights the walls only indirectly, from a small bright patch: the
    # reference needs more samples there to keep its own noise well below the tolerance.
    ref = cycles_oracle.bake_corner_radiance(objects, samples=256 if case.startswith("sun") else 128)
    ref = np.concatenate([ref[o.name] for o in objects])
    err = relative_rmse(ours, ref)
    print(f"{case}: luminance relative RMSE vs Cycles {err:.4f}; {report.summary()}")
    assert err <= 0.05


def _shaded_bulb(wall_corners, resolution, shade=0.0):
    """A wall beside a bulb (a sphere light, r = 5 cm) inside an open tube shade (black, or of
    albedo ``shade``): the shade's rims cast soft shadows across the wall, and their slivers of
    light."""
    from radiosity_baker.core.demo_scenes import grid_quad, tube
    from radiosity_baker.operators.demo import black_world, mesh_object, new_material

    wall = mesh_object("Wall", *grid_quad(wall_corners, *resolution),
                       new_material("White", (0.8, 0.8, 0.8)))
    v, f = tube((0.0, 0.5), 0.16, 1.5, 1.75, segments=24, rings=2)
    mesh_object("Shade", v, f, new_material("Shade", (shade,) * 3))
    black_world(__import__("bpy").context.scene)
    scenes.add_light("POINT", (0.0, 0.5, 1.62), energy=40.0, shadow_soft_size=0.05)
    return wall


def test_lamp_shade_penumbra_matches_cycles(fresh_blend):
    """Across the shade's soft shadows the default 16 light samples are not enough: one
    stratified pattern moved in steps of 1/16 (a band 40 % off Cycles) and missed the sliver of
    bulb over the top rim whole (a black band where Cycles has light). Penumbra points are
    measured again, finer, and points whose view of the light's outline disagrees with their
    samples count as penumbra (before: 15 % relative RMSE here). At 8 × the samples (128) the
    finer pattern's own steps and noise were still 3.1 % here; at 32 × (512), 1.25 %."""
    import radiosity_baker

    wall = _shaded_bulb([(0.6, 1.25, 2.8), (0.6, 1.25, 1.0), (0.6, -0.25, 1.0), (0.6, -0.25, 2.8)],
                        (6, 7))
    assert wall.data.polygons[0].normal.x < 0          # faces the lamp
    radiosity_baker.bake(side_output="FRONT")
    ours = corner_radiance(wall)
    ref = cycles_oracle.bake_corner_radiance([wall], samples=128)["Wall"]
    err = relative_rmse(ours, ref)
    print(f"lamp shade penumbra: relative RMSE vs Cycles {err:.4f}")
    assert err <= 0.02
    # The band over the top rim, lit only by the bulb's top: lit in both.
    z = np.array([wall.data.vertices[l.vertex_index].co.z for l in wall.data.loops])
    band = np.abs(z - 2.029) < 0.01
    assert (ref[band].mean(axis=1) > 0.05).all() and (ours[band].mean(axis=1) > 0.05).all()


def test_ray_gathering_sees_a_white_lamp_shade_lit_inside_by_its_bulb(fresh_blend):
    """Ray gathering, the wall beside a bulb in a white open shade: most of the wall's light is
    the shade's inside, 100 times brighter than the wall and 5 % of its view. 16 probe rays
    missed it at random, and a wall corner whose probes all left the scene gathered nothing
    (the wall came out at 62 % of Cycles); and the shade's inside, whose rays meet the far
    side's back, counted as the inside of a closed object (94 %). Cycles at 1024 samples: its
    bright, small shade is noise at fewer (a relative RMSE of 0.18 against 0.12)."""
    import radiosity_baker

    wall = _shaded_bulb([(0.6, 1.25, 2.8), (0.6, 1.25, 1.0), (0.6, -0.25, 1.0), (0.6, -0.25, 2.8)],
                        (6, 7), shade=0.8)
    radiosity_baker.bake(side_output="FRONT", solver="RAY_GATHER")
    ours = corner_radiance(wall)
    ref = cycles_oracle.bake_corner_radiance([wall], samples=1024)["Wall"]
    ratio = luminance(ours).mean() / luminance(ref).mean()
    err = relative_rmse(ours, ref)
    print(f"white shade, ray gathering: mean {ratio:.4f} of Cycles, relative RMSE {err:.4f}")
    assert abs(ratio - 1) < 0.05
    assert err <= 0.15


def test_ray_gathering_lights_a_blocks_base_from_the_lit_floor_beside_it(fresh_blend):
    """Ray gathering, a block on the floor under a point light: the floor's elements, split
    finer where the light changes, have an edge along the block's lit sides, and its corners
    are shared with the floor under the block — a point on the base line, whose shadow rays
    graze the block's side, lit by nothing. The block's base gathered the floor beside it from
    those corners and came out at half of Cycles along them (the base row at 80 %); its
    contact rays take the lamp's light where they land on the floor (the row at 97 %)."""
    import radiosity_baker
    from radiosity_baker.core.demo_scenes import box_mesh, grid_quad
    from radiosity_baker.operators.demo import black_world, mesh_object, new_material

    white = new_material("White", (0.8, 0.8, 0.8))
    mesh_object("Floor", *grid_quad([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], 5, 5), white)
    spec = box_mesh("Block", (-0.25, -0.25, 0.0), (0.25, 0.25, 0.5), None, resolution=6,
                    open_bottom=True)
    block = mesh_object("Block", spec.vertices, spec.faces, white)
    black_world(__import__("bpy").context.scene)
    scenes.add_light("POINT", (0.6, 0.6, 1.2), energy=40.0, shadow_soft_size=0.05)
    radiosity_baker.bake(side_output="FRONT", solver="RAY_GATHER")
    ours = corner_radiance(block)
    ref = cycles_oracle.bake_corner_radiance([block], samples=256)["Block"]
    co = np.array([block.data.vertices[l.vertex_index].co[:] for l in block.data.loops])
    loop_normal = np.zeros((len(block.data.loops), 3))
    for p in block.data.polygons:
        loop_normal[list(p.loop_indices)] = p.normal[:]
    base = np.abs(co[:, 2]) < 1e-6
    # The lit sides (+x, +y), between their edges: lit by the lamp and by the floor beside.
    along = np.where(loop_normal[:, 0] > 0.5, co[:, 1], co[:, 0])
    lit = base & ((loop_normal[:, 0] > 0.5) | (loop_normal[:, 1] > 0.5)) & (np.abs(along) < 0.2)
    row = luminance(ours[base]).mean() / luminance(ref[base]).mean()
    sides = luminance(ours[lit]) / luminance(ref[lit])
    err = relative_rmse(ours, ref)
    print(f"block's base: row {row:.4f} of Cycles, lit sides {np.round(sides, 3)}; "
          f"relative RMSE {err:.4f}")
    assert lit.sum() >= 4
    assert abs(row - 1) < 0.08
    assert (np.abs(sides - 1) < 0.1).all()
    assert err <= 0.04


def test_sphere_light_across_the_horizon_matches_cycles(fresh_blend):
    """A vertical face just under a bulb (a lamp's pole): the sphere light's centre is below the
    face's horizon, its top above — lit by that top, as in Cycles (it was black)."""
    import radiosity_baker
    from radiosity_baker.core.demo_scenes import grid_quad
    from radiosity_baker.operators.demo import black_world, mesh_object, new_material

    # Faces +x, 2.5 cm off the bulb's axis, its top 17 cm under the bulb's centre.
    face = mesh_object("Pole", *grid_quad([(0.025, -0.05, 1.3), (0.025, 0.05, 1.3),
                                           (0.025, 0.05, 1.45), (0.025, -0.05, 1.45)], 2, 3),
                       new_material("White", (0.8, 0.8, 0.8)))
    assert face.data.polygons[0].normal.x > 0
    black_world(__import__("bpy").context.scene)
    scenes.add_light("POINT", (0.0, 0.0, 1.62), energy=40.0, shadow_soft_size=0.05)
    radiosity_baker.bake(side_output="FRONT")
    ours = corner_radiance(face)
    ref = cycles_oracle.bake_corner_radiance([face], samples=128)["Pole"]
    top = np.array([face.data.vertices[l.vertex_index].co.z for l in face.data.loops]) > 1.44
    print(f"horizon: top corners ours {ours[top].mean():.4f}, Cycles {ref[top].mean():.4f}")
    assert ref[top].mean() > 0
    assert abs(ours[top].mean() / ref[top].mean() - 1) < 0.05
    assert relative_rmse(ours, ref) <= 0.08
