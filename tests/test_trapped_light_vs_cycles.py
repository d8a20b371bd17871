"""Light trapped behind a lamp stays there: lamps flush with, or a millimetre or a centimetre from,
a surface, modelled as users model them, against Cycles.

An Emission shader emits from both sides (in Cycles and here), so a lamp's back lights what it is
pressed against: the inside of a luminaire's housing, the wall behind a panel. In Cycles that light
stays there; an element reaching both behind the lamp and beside it, or a corner at the lamp's rim,
sent it into the room (core/imprint.py says how the faces are now cut so it cannot).

Reference: Cycles COMBINED image bakes (tests/cycles_oracle.py) of the same file, two seeds of
:data:`SAMPLES` samples per texel (:data:`HOUSING_SAMPLES` for a ceiling box). Judged per surface (each object; a housing's outer sides on
their own): its mean within 2 % of Cycles' and its per-corner error within 3 % beyond the
reference's noise — the error's square taken as the mean over corners of (ours − A)(ours − B),
A and B the two seeds, whose expectation is the squared error against the noise-free answer.
Left out: emitting faces (both exact), a housing's top pressed against the ceiling and the
ceiling corners under it (nobody sees them; Cycles' value there depends on which of two
coincident faces a ray meets).

Before the cut (main at 05e4d41), default solver: flush box room +13 %, panel 1 mm before a
wall +7.5 %, 1 cm +7.6 %, on the floor 1 mm +6.2 %, 1 cm +5.8 %, the pyramid's lamp 1 mm
above the floor: pyramid +19 %, walls +30 %.
"""
import numpy as np
import pytest

from conftest import corner_radiance, luminance
import cycles_oracle
import scenes

pytestmark = pytest.mark.cycles

SAMPLES = 128
#: The housing's small outer sides take more: at 128 their corners' noise is 2.2 %.
HOUSING_SAMPLES = 512
MEAN_TOLERANCE = 0.02
CORNER_TOLERANCE = 0.03
#: The box a ceiling luminaire occupies in x and y, and the room.
FOOT = (0.7, 1.3)
ROOM = (2.0, 2.0, 1.5)


def _materials():
    from radiosity_baker.operators.demo import new_material
    lamp = new_material("Lamp", (0.0, 0.0, 0.0), emission=(1.0, 1.0, 1.0), strength=20.0)
    housing = new_material("Housing", (0.7, 0.7, 0.7))
    return lamp, housing


def _flush_box():
    """A 60 × 60 × 5 cm housing whose top touches the ceiling, its bottom the emitting panel."""
    objects = scenes.room(size=ROOM, resolution=4)
    lamp, housing = _materials()
    objects.append(scenes.box("Housing", (FOOT[0], FOOT[0], 1.45), (FOOT[1], FOOT[1], 1.5),
                              housing, bottom=lamp))
    return objects


def _recessed_box(gap):
    """A housing above a hole in the ceiling, its panel ``gap`` above the ceiling's plane."""
    objects = scenes.room(size=ROOM, resolution=4, window=(*FOOT, *FOOT))
    lamp, housing = _materials()
    objects.append(scenes.box("Housing", (FOOT[0], FOOT[0], 1.5), (FOOT[1], FOOT[1], 1.6),
                              housing, open_bottom=True))
    z = 1.5 + gap
    objects.append(scenes.quad("Panel", [(FOOT[0], FOOT[0], z), (FOOT[0], FOOT[1], z),
                                         (FOOT[1], FOOT[1], z), (FOOT[1], FOOT[0], z)], lamp))
    return objects


def _wall_panel(gap):
    """A 60 × 50 cm emitting panel hung ``gap`` in front of the wall at x = 2, facing the room."""
    objects = scenes.room(size=ROOM, resolution=4)
    lamp, _ = _materials()
    x = ROOM[0] - gap
    objects.append(scenes.quad("Panel", [(x, 0.7, 0.5), (x, 0.7, 1.0), (x, 1.3, 1.0),
                                         (x, 1.3, 0.5)], lamp))
    return objects


def _floor_panel(gap):
    """A 60 × 60 cm emitting panel lying ``gap`` above the floor, facing up."""
    objects = scenes.room(size=ROOM, resolution=4)
    lamp, _ = _materials()
    objects.append(scenes.quad("Panel", [(0.7, 0.7, gap), (1.3, 0.7, gap), (1.3, 1.3, gap),
                                         (0.7, 1.3, gap)], lamp))
    return objects


def _pyramid_lamp(gap):
    """The seed's translucent pyramid (half Diffuse, half Translucent BSDF) over an emitting
    square lying ``gap`` above the floor inside it."""
    objects = scenes.room(size=ROOM, resolution=4)
    lamp, _ = _materials()
    shade = scenes.translucent_material("Shade", (0.8, 0.7, 0.6), (0.9, 0.8, 0.5), fac=0.5)
    objects.append(scenes.pyramid("Pyramid", (0.5, 0.5, 1.5, 1.5), (1.0, 1.0, 0.9), shade))
    objects.append(scenes.quad("Panel", [(0.8, 0.8, gap), (1.2, 0.8, gap), (1.2, 1.2, gap),
                                         (0.8, 1.2, gap)], lamp))
    return objects


def _surfaces(objects):
    """{surface name: (object name, loop indices)} of what is judged (see the module)."""
    out = {}
    for o in objects:
        mesh = o.data
        co = np.array([v.co[:] for v in mesh.vertices])
        loops = []
        sides = []
        for p in mesh.polygons:
            mat = mesh.materials[p.material_index]
            if mat is not None and mat.name == "Lamp":
                continue
            if o.name == "Housing" and (abs(p.normal.z) > 0.5 or
                                        min(co[v][2] for v in p.vertices) >= ROOM[2]):
                continue       # its top against the ceiling; a recessed one is above the room
            for li in p.loop_indices:
                v = co[mesh.loops[li].vertex_index]
                under = (o.name == "Ceiling" and v[2] == ROOM[2]
                         and FOOT[0] < v[0] < FOOT[1] and FOOT[0] < v[1] < FOOT[1])
                if not under:
                    (sides if o.name == "Housing" else loops).append(li)
        if loops:
            out[o.name] = (o.name, np.array(loops))
        if sides:
            out["Housing sides"] = (o.name, np.array(sides))
    return out


def _judge(objects, reference, label, skip=(), **settings):
    """Bake with ``settings`` and return the failures (surface: figures) against Cycles, not
    judging the surfaces in ``skip``."""
    import radiosity_baker

    report = radiosity_baker.bake(**settings)
    ref_a, ref_b = reference
    failures = []
    lines = []
    for surface, (name, loops) in _surfaces(objects).items():
        ours = luminance(corner_radiance(next(o for o in objects if o.name == name)))[loops]
        a, b = luminance(ref_a[name])[loops], luminance(ref_b[name])[loops]
        mean_ref = 0.5 * (a.mean() + b.mean())
        ratio = ours.mean() / mean_ref
        corner = np.sqrt(max(float(np.mean((ours - a) * (ours - b))), 0.0)) / mean_ref
        noise = np.sqrt(np.mean((a - b) ** 2) / 4.0) / mean_ref
        lines.append(f"{surface} {ratio:.3f}/{corner:.3f}")
        if surface not in skip and (abs(ratio - 1.0) > MEAN_TOLERANCE
                                    or corner > CORNER_TOLERANCE):
            failures.append(f"{surface}: mean {ratio:.3f} of Cycles', corners {corner:.1%} off "
                            f"(reference noise {noise:.1%})")
    print(f"{label}: mean ratio / corner error vs Cycles: {', '.join(lines)}; {report.summary()}")
    return failures


def _reference(objects, samples):
    return tuple(cycles_oracle.bake_corner_radiance(objects, samples=samples, seed=seed)
                 for seed in (0, 1))


#: name → (build, reference samples, more solvers). Progressive refinement, stopping at 1 %
#: unshot, leaves the housing's sides 4 % dark at the panel's rim (0.25 against 0.28; at 0.1 %
#: unshot 0.27): its ambient term, not trapped light, so only the room is judged for it.
ROOMS = {
    "flush_box": (_flush_box, HOUSING_SAMPLES, ("RAY_GATHER", "PROGRESSIVE")),
    "recessed_box_1mm": (lambda: _recessed_box(0.001), SAMPLES, ()),
    "wall_panel_1mm": (lambda: _wall_panel(0.001), SAMPLES, ("RAY_GATHER", "PROGRESSIVE")),
    "wall_panel_1cm": (lambda: _wall_panel(0.01), SAMPLES, ()),
    "floor_panel_1mm": (lambda: _floor_panel(0.001), SAMPLES, ()),
    "floor_panel_1cm": (lambda: _floor_panel(0.01), SAMPLES, ()),
}


@pytest.mark.parametrize("room", list(ROOMS))
def test_trapped_light_stays_trapped(fresh_blend, room):
    build, samples, more_solvers = ROOMS[room]
    objects = build()
    reference = _reference(objects, samples)
    failures = [f"{room} (default solver) {f}" for f in _judge(objects, reference, room)]
    for solver in more_solvers:
        skip = ("Housing sides",) if solver == "PROGRESSIVE" else ()
        failures += [f"{room} ({solver}) {f}" for f in
                     _judge(objects, reference, f"{room} {solver}", skip, solver=solver)]
    assert not failures, "; ".join(failures)


#: The pyramid's own reference takes more samples: its walls are lit only through it (at 128
#: spp their corners' noise is 4–6 %).
PYRAMID_SAMPLES = 512
#: Each of its surfaces, and the mean of its four walls (see the test).
PYRAMID_SURFACE_TOLERANCE = 0.03
PYRAMID_WALLS_TOLERANCE = 0.02


def test_light_under_a_translucent_pyramid_stays_under_it(fresh_blend):
    """The seed's translucent pyramid over an emitting square lying 1 mm above the floor: the
    square's back lights the floor under it only. Before the cut the room read +1.6…3.5 % and
    the pyramid +3.9 % (its square's rim glow spread over 16 cm floor elements).

    Held to 3 % per surface and 2 % for the walls' mean, not 2 % per surface: what is left is
    not trapped light but the room's discretisation in light that comes through the pyramid —
    with the square 20 cm up, where nothing is cut, the walls read 0.7–2 % under Cycles before
    the translucent bubbles; with 8 cm elements instead of 16 (the pyramid's own are 6 cm)
    0.8–1.6 % — and ray gathering's noise between the four walls, which are alike (1.6 %
    apart)."""
    objects = _pyramid_lamp(0.001)
    ref_a, ref_b = _reference(objects, PYRAMID_SAMPLES)
    import radiosity_baker
    report = radiosity_baker.bake()
    ratios = {}
    for surface, (name, loops) in _surfaces(objects).items():
        ours = luminance(corner_radiance(next(o for o in objects if o.name == name)))[loops]
        a, b = luminance(ref_a[name])[loops], luminance(ref_b[name])[loops]
        ratios[surface] = ours.mean() / (0.5 * (a.mean() + b.mean()))
    walls = np.mean([ratios[w] for w in ("Front", "Back", "Left", "Right")])
    print(f"pyramid lamp 1 mm: mean ratio vs Cycles "
          f"{', '.join(f'{k} {v:.3f}' for k, v in ratios.items())}; walls {walls:.3f}; "
          f"{report.summary()}")
    assert all(abs(r - 1.0) <= PYRAMID_SURFACE_TOLERANCE for r in ratios.values()), ratios
    assert abs(walls - 1.0) <= PYRAMID_WALLS_TOLERANCE


#: Lightmaps: texels per metre, and the bound on each surface's mean over its texels (Cycles'
#: texels at 256 spp are noisier than its corners: a texel is one sample set, a corner ten).
LIGHTMAP_DENSITY = 16.0
LIGHTMAP_SAMPLES = 256


@pytest.mark.parametrize("room", ["flush_box", "wall_panel_1mm"])
def test_trapped_light_stays_trapped_in_lightmaps(fresh_blend, room):
    """The same rooms baked to one shared lightmap: each room surface's mean over its texels
    within 2 % of Cycles' image bake on the same UVs (texels under the housing left out)."""
    import radiosity_baker
    import lightmap_oracle
    from radiosity_baker.operators import adapter

    objects = ROOMS[room][0]()
    report = radiosity_baker.bake(output="LIGHTMAP", lightmap_shared=True,
                                  lightmap_density=LIGHTMAP_DENSITY)
    ours = lightmap_oracle.read_image(report.lightmaps[0])
    H, W = ours.shape[:2]
    uv = adapter.LIGHTMAP_UV
    cyc = lightmap_oracle.bake_image(objects, uv, W, H, samples=LIGHTMAP_SAMPLES)
    failures, lines = [], []
    for o in objects:
        if o.name in ("Panel", "Housing"):
            continue
        x, y, world = lightmap_oracle.texel_world(o, uv, W, H)
        under = ((world[:, 2] > ROOM[2] - 1e-6) & (world[:, 0] > FOOT[0]) & (world[:, 0] < FOOT[1])
                 & (world[:, 1] > FOOT[0]) & (world[:, 1] < FOOT[1]))
        a, b = luminance(ours[y, x][~under]), luminance(cyc[y, x][~under])
        ratio = a.mean() / b.mean()
        lines.append(f"{o.name} {ratio:.3f}")
        if abs(ratio - 1.0) > MEAN_TOLERANCE:
            failures.append(f"{o.name}: mean {ratio:.3f} of Cycles'")
    print(f"{room} lightmap, mean over texels vs Cycles: {', '.join(lines)}; {report.summary()}")
    assert not failures, "; ".join(failures)
