"""The Cornell box baked with default settings agrees with Cycles at every face corner.

Reference: a Cycles COMBINED bake of the same scene at 256 samples per texel (tests/
cycles_oracle.py); geometry and colours from the Cornell Program of Computer Graphics' "Cornell Box
Data" (shared/docs/reference-data.md), light just above a hole in the ceiling. Tolerance: 5 %
luminance relative RMSE over all corners (the engine issue's figure); the reference's own noise at
256 spp is about 2.3 % by the same measure (two seeds, measured here).
"""
import numpy as np
import pytest

from conftest import corner_radiance, luminance, relative_rmse
import cycles_oracle

pytestmark = pytest.mark.cycles


def test_cornell_box_matches_cycles_256spp(fresh_blend):
    # Both the default solver and RAY_GATHER, against one reference bake.
    import radiosity_baker
    from radiosity_baker.operators import demo

    objects = demo.cornell_scene(resolution=8)
    report = radiosity_baker.bake()
    ours = {o.name: corner_radiance(o) for o in objects}
    ref = cycles_oracle.bake_corner_radiance(objects, samples=256)
    names = [o.name for o in objects if o.name != "Light"]
    a = np.concatenate([ours[n] for n in names])
    b = np.concatenate([ref[n] for n in names])
    err = relative_rmse(a, b)
    per_object = {n: round(relative_rmse(ours[n], ref[n]), 4) for n in names}
    print(f"Cornell: luminance relative RMSE {err:.4f}; per object {per_object}; {report.summary()}")
    assert report.unshot_fraction <= 0.01
    assert err <= 0.05, per_object
    # The ray-gathering solver (the large scenes' one) against the same reference.
    rg = radiosity_baker.bake(solver="RAY_GATHER")
    ours = {o.name: corner_radiance(o) for o in objects}
    a = np.concatenate([ours[n] for n in names])
    err_rg = relative_rmse(a, b)
    per_object = {n: round(relative_rmse(ours[n], ref[n]), 4) for n in names}
    print(f"Cornell, ray gather: {err_rg:.4f}; per object {per_object}; {rg.summary()}")
    assert rg.solver == "RAY_GATHER" and rg.unshot_fraction <= 0.01
    assert err_rg <= 0.05, per_object


def test_cornell_direct_light_matches_cycles_in_the_penumbrae(fresh_blend):
    # The light's direct light alone — its first shot, no interreflection — against Cycles
    # with no bounces, 128 spp (its noise: about 0.3 %). The blocks' soft shadows are where a
    # sampled light is noisiest: 9 rays per light element gave 2.3 %, the penumbra re-measure
    # 0.9 %.
    import radiosity_baker
    from radiosity_baker.operators import demo

    objects = demo.cornell_scene(resolution=8)
    receivers = [o for o in objects if o.name != "Light"]
    # The light's 8 patches (4 faces, both sides emit) are the only unshot power at the start:
    # one step of 8 shots shoots exactly them.
    report = radiosity_baker.bake(solver="PROGRESSIVE", overshoot=False, ambient=False,
                                  shots_per_step=8, max_shots=8, side_output="FRONT")
    assert report.shots == 8
    ours = np.concatenate([corner_radiance(o) for o in receivers])
    ref = cycles_oracle.bake_corner_radiance(receivers, samples=128, bounces=0)
    ref = np.concatenate([ref[o.name] for o in receivers])
    err = relative_rmse(ours, ref)
    print(f"Cornell direct light: luminance relative RMSE {err:.4f}; {report.summary()}")
    assert err <= 0.015


def test_cornell_block_bases_match_cycles_with_the_contact_gather(fresh_blend, monkeypatch):
    # Where the blocks stand on the floor the floor has no corners: ray gathering's table shows
    # a block's lowest corners the floor's light interpolated from corners a few centimetres
    # away (lit, or in the block's shadow), not the light right at the base. The contact gather
    # takes the emitters' direct light at the points their near rays hit. Against Cycles at
    # 256 spp on the blocks' corners at the floor (measured 11.4 % without, 4.9 % with).
    solver = "RAY_GATHER"
    import radiosity_baker
    from radiosity_baker.core import solver as engine
    from radiosity_baker.operators import demo

    objects = demo.cornell_scene(resolution=8)
    blocks = [o for o in objects if o.name in ("ShortBlock", "TallBlock")]
    ref = cycles_oracle.bake_corner_radiance(blocks, samples=256)

    def base_error():
        values = {o.name: corner_radiance(o) for o in blocks}
        a, b = [], []
        for o in blocks:
            z = np.array([(o.matrix_world @ o.data.vertices[loop.vertex_index].co).z
                          for loop in o.data.loops])
            a.append(values[o.name][z < 1e-3])
            b.append(ref[o.name][z < 1e-3])
        a, b = np.concatenate(a), np.concatenate(b)
        assert len(a) == 56
        return relative_rmse(a, b)

    report = radiosity_baker.bake(solver=solver, side_output="FRONT")
    with_contact = base_error()
    radiosity_baker.clear()                          # a bake again, not a relight of that one
    monkeypatch.setattr(engine, "_CONTACT_SHARE", 2.0)    # no receiver is on a contact line
    plain = radiosity_baker.bake(solver=solver, side_output="FRONT")
    without = base_error()
    print(f"{solver} block bases: {with_contact:.4f} with the contact gather, {without:.4f} "
          f"without; rays {report.rays} against {plain.rays}")
    assert report.rays > plain.rays
    assert with_contact <= 0.06
    assert with_contact <= 0.5 * without


def test_cornell_room_edges_are_not_darker_than_cycles(fresh_blend):
    # Where the ceiling meets a wall, or two walls meet, the light a corner gathers dips like
    # d·log d within the last millimetre (half its hemisphere is the other face, seen ever
    # closer to its own edge); ray gathering's rays start 1.5 % of an element inside the face,
    # where Cycles' texels next to the corner see it. The room's 140 corners on those edges,
    # their light summed, against Cycles at 128 spp (measured against the bench's 512 spp
    # reference, whose two seeds agree to 10⁻⁵: 1.73 % darker with the rays starting at the
    # receiver points, 0.46 % with them inset; 0.87 % since the tall block's hot top is shot with
    # analytic rows, which took the walls 0.2-0.4 % darker and the ceiling brighter, and the
    # whole box's error from 0.76 to 0.69 %; here 1.02 %).
    import radiosity_baker
    from radiosity_baker.operators import demo

    objects = demo.cornell_scene(resolution=8)
    room = [o for o in objects if o.name in ("Ceiling", "BackWall", "LeftWall", "RightWall")]
    radiosity_baker.bake(solver="RAY_GATHER", visibility_samples=64, side_output="FRONT")
    ref = cycles_oracle.bake_corner_radiance(room, samples=128)
    ours_sum = ref_sum = 0.0
    count = 0
    for o in room:
        p = np.array([o.matrix_world @ o.data.vertices[loop.vertex_index].co
                      for loop in o.data.loops])
        lo, hi = p.min(axis=0), p.max(axis=0)
        spans = hi - lo > 1e-2
        on_edge = ((np.isclose(p, lo, atol=1e-3) | np.isclose(p, hi, atol=1e-3))
                   & spans).any(axis=1)
        # The concave edges only: not the open front (y = 0), not the floor's (z = 0).
        edge = on_edge & ~np.isclose(p[:, 1], 0.0, atol=1e-3) & ~np.isclose(p[:, 2], 0.0,
                                                                            atol=1e-3)
        ours_sum += float(luminance(corner_radiance(o)[edge]).sum())
        ref_sum += float(luminance(ref[o.name][edge]).sum())
        count += int(edge.sum())
    ratio = ours_sum / ref_sum
    print(f"Cornell room edges: {count} corners, ours / Cycles {ratio:.4f}")
    assert count == 140
    assert abs(ratio - 1.0) < 0.015
