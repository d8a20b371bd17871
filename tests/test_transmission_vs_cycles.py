"""Diffuse transmission (Translucent BSDF; thin translucent surfaces as in Rushmeier 1986)
agrees with Cycles: a translucent pyramid and a lampshade, each around a point light in a room.

Reference: a Cycles COMBINED bake of the same scene (tests/cycles_oracle.py), 128 samples per
texel, 10 texels per corner, on every face corner of every object. Tolerance: luminance relative
RMSE ≤ 5 %, as for the light types (tests/test_lights_vs_cycles.py). Cycles bakes the side the
normal points to; the translucent shapes' normals point outward, so it is their outer side — lit
only through the material — that both compare. The reference's own noise at 128 samples,
measured as seed 0 against seed 1 on the lampshade in an 8 × 8 room grid, is 3.0 % between the
two (≈ 2.1 % each; 5–7 % per wall, 1.2 % on the shade).
"""
import numpy as np
import pytest

from conftest import corner_radiance, luminance, relative_rmse
import cycles_oracle
import scenes

pytestmark = pytest.mark.cycles

SAMPLES = 128


def _compare(objects, report, label):
    """Relative RMSE of every corner of ``objects`` vs Cycles, printed with each object's."""
    ours = {o.name: corner_radiance(o) for o in objects}
    ref = cycles_oracle.bake_corner_radiance(objects, samples=SAMPLES)
    err = relative_rmse(np.concatenate([ours[o.name] for o in objects]),
                        np.concatenate([ref[o.name] for o in objects]))
    per_object = ", ".join(f"{o.name} {relative_rmse(ours[o.name], ref[o.name]):.4f}" for o in objects)
    print(f"{label}: luminance relative RMSE vs Cycles {err:.4f} ({per_object}); {report.summary()}")
    return err, ours, ref


def test_translucent_pyramid_around_a_point_light_matches_cycles(fresh_blend):
    import radiosity_baker

    # Room floor grid lines (every 0.5 m) run along the pyramid's base edges, so no floor face
    # reaches both inside and outside it.
    objects = scenes.room(resolution=4)
    shade = scenes.translucent_material("Pyramid", (0.8, 0.7, 0.6), (0.9, 0.8, 0.5), fac=0.5)
    objects.append(scenes.pyramid("Pyramid", (0.5, 0.5, 1.5, 1.5), (1.0, 1.0, 0.9), shade))
    scenes.add_light("POINT", (1.0, 1.0, 0.3), energy=60.0, shadow_soft_size=0.0)
    # Default side output (AUTO): the lit-through outer side must be kept, not flipped inward.
    report = radiosity_baker.bake()
    err, ours, _ = _compare(objects, report, "pyramid")
    radiosity_baker.bake(side_output="FRONT")
    assert all(np.array_equal(ours[o.name], corner_radiance(o)) for o in objects)
    # The room outside sees the light only through the pyramid.
    assert luminance(ours["Ceiling"]).min() > 0
    assert err <= 0.05


def test_lampshade_transmits_light_and_matches_cycles(fresh_blend):
    import radiosity_baker

    objects = scenes.room(resolution=6)
    shade = scenes.translucent_material("Lampshade", (0.9, 0.85, 0.7), (0.9, 0.8, 0.6), fac=0.4)
    objects.append(scenes.open_cylinder("Shade", (1.0, 1.0), 0.25, 0.75, 1.1, shade,
                                        segments=20, rings=4))
    scenes.add_light("POINT", (1.0, 1.0, 0.92), energy=60.0, shadow_soft_size=0.0)
    report = radiosity_baker.bake()
    err, ours, _ = _compare(objects, report, "lampshade")
    assert err <= 0.05

    # Control: the same shade with Fac = 0 (diffuse only, τ = 0). Its outer side then sees only
    # the room; with transmission it is lit through the shade from the bulb. FRONT: show the
    # outer side even where it is nearly unlit (AUTO could show the inner one there). Only a mean
    # is wanted, so a looser stop suffices.
    outer = luminance(ours["Shade"]).mean()
    shade.node_tree.nodes["Mix Shader"].inputs["Fac"].default_value = 0.0
    control = radiosity_baker.bake(side_output="FRONT", unshot_threshold=0.05)
    dark = luminance(corner_radiance(objects[-1])).mean()
    print(f"lampshade outer side: mean luminance {outer:.4f} with τ, {dark:.4f} with τ = 0; "
          f"{control.summary()}")
    assert outer > 0 and dark < 0.25 * outer
