"""The solvers: furnace accuracy, overshooting, Gauss-Seidel against shooting, convergence
you can trust (error estimate, energy balance, limits, progress)."""
import numpy as np
import pytest

from radiosity_baker.core import BakeSettings, bake_scene
from radiosity_baker.core import demo_scenes as ds
from radiosity_baker.core.solver import LUMINANCE


def furnace(rho, le=1.0, resolution=3):
    return ds.to_scene(ds.closed_box(resolution=resolution), {"Box": ((rho,) * 3, (le,) * 3)})


def bright_room(rho=0.9, resolution=2):
    return ds.to_scene(*ds.bright_room(rho, resolution))


def inner_corners(result):
    return result.corner_radiance[result.scene.geometry.faces >= 0]


def rel_rmse(a, b):
    la, lb = a @ LUMINANCE, b @ LUMINANCE
    return float(np.sqrt(np.mean((la - lb) ** 2)) / np.mean(lb))


@pytest.mark.parametrize("solver", ["PROGRESSIVE", "GAUSS_SEIDEL", "RAY_GATHER"])
@pytest.mark.parametrize("rho", [0.5, 0.9, 0.99])
def test_furnace_within_a_thousandth(solver, rho):
    # White furnace (reference-data.md): every corner of a closed box of uniform Le = 1 and ρ
    # shows Le / (1 − ρ); the issue asks 0.1 %. Overshooting is on (the default).
    r = bake_scene(furnace(rho), BakeSettings(solver=solver, unshot_threshold=2e-4))
    assert r.report.solver == solver
    assert np.abs(inner_corners(r) * (1 - rho) - 1).max() < 1e-3
    assert r.report.energy["balance_error"] < 1e-3


@pytest.mark.xfail(strict=True, reason=(
    "known defect: overshooting overshoots a rho = 0.999 furnace by 5-23 % in most shooting "
    "orders (the ambient overshoot is clamped at zero, so nothing speeds the way back) and "
    "stops at the shot limit; of seeds 0-5 only 0 and 4 converge"))
def test_furnace_at_0999_overshooting_converges_within_bounded_shots():
    # ρ = 0.999: the answer is 1000 Le, built over thousands of bounces. Overshooting should
    # reach it within 1 % in at most 12 shots per patch, with the ambient term off (so the
    # ambient term is not what makes the value right), in every shooting order (the seed
    # shuffles equal ranks: one lucky order is not a fix); plain shooting has not got there
    # after the same shots.
    scene = furnace(0.999)
    for seed in range(4):
        r = bake_scene(scene, BakeSettings(solver="PROGRESSIVE", ambient=False, seed=seed))
        patches = r.hierarchy.n_patches
        assert r.report.unshot_fraction <= 0.01, seed
        assert r.report.shots <= 12 * patches
        assert np.abs(inner_corners(r) / 1000.0 - 1).max() < 0.01, seed
    plain = bake_scene(scene, BakeSettings(solver="PROGRESSIVE", ambient=False, overshoot=False,
                                           max_shots=r.report.shots))
    assert plain.report.unshot_fraction > 0.5
    assert inner_corners(plain).min() < 600.0


def test_furnace_at_0999_gathering_converges_in_a_few_sweeps():
    # The gathering solver gets to 1000 Le (its ambient coarse correction), in a few sweeps;
    # plain shooting, after 12 shots per patch, is far from it.
    scene = furnace(0.999)
    gs = bake_scene(scene, BakeSettings(solver="GAUSS_SEIDEL", ambient=False))
    assert gs.report.iterations <= 10
    assert np.abs(inner_corners(gs) / 1000.0 - 1).max() < 0.01
    plain = bake_scene(scene, BakeSettings(solver="PROGRESSIVE", ambient=False, overshoot=False,
                                           max_shots=12 * gs.hierarchy.n_patches))
    assert plain.report.unshot_fraction > 0.5
    assert inner_corners(plain).min() < 600.0


def test_overshooting_halves_the_shots_in_a_bright_room():
    # A closed room of reflectance 0.9 lit by a small lamp (not a furnace: the light is far from
    # uniform). Shots to 1 % unshot with and without overshooting; the issue asks ≥ 2×.
    scene = bright_room(0.9)
    plain = bake_scene(scene, BakeSettings(solver="PROGRESSIVE", overshoot=False))
    over = bake_scene(scene, BakeSettings(solver="PROGRESSIVE", overshoot=True))
    assert plain.report.unshot_fraction <= 0.01 and over.report.unshot_fraction <= 0.01
    assert plain.report.shots >= 2 * over.report.shots, (plain.report.shots, over.report.shots)
    # …and the answer is the same one.
    assert rel_rmse(inner_corners(over), inner_corners(plain)) < 0.01


def test_gauss_seidel_jacobi_and_progressive_agree():
    # The same small scene (a room with two blocks and a lamp) solved by gathering with the full
    # matrix and by shooting: within 0.5 % (luminance RMSE over every corner).
    scene = ds.to_scene(*ds.shadow_room(2, 2))
    tight = dict(unshot_threshold=1e-3)
    results = {s: bake_scene(scene, BakeSettings(solver=s, **tight))
               for s in ("PROGRESSIVE", "GAUSS_SEIDEL", "JACOBI")}
    ref = inner_corners(results["PROGRESSIVE"])
    for s in ("GAUSS_SEIDEL", "JACOBI"):
        assert results[s].report.solver == s
        assert rel_rmse(inner_corners(results[s]), ref) < 0.005, s
    plain = bake_scene(scene, BakeSettings(solver="PROGRESSIVE", overshoot=False, **tight))
    assert rel_rmse(inner_corners(plain), ref) < 0.005


def test_auto_picks_gauss_seidel_only_where_the_matrix_fits():
    scene = ds.to_scene(*ds.shadow_room(2, 2))
    small = bake_scene(scene, BakeSettings(unshot_threshold=0.05))
    assert small.report.solver == "GAUSS_SEIDEL"
    tiny_budget = bake_scene(scene, BakeSettings(unshot_threshold=0.05, matrix_budget_mb=0.01))
    assert tiny_budget.report.solver == "RAY_GATHER"


def open_box(rho):
    """A unit cube without its top; only the bottom emits (Le = 1, both sides, as Cycles)."""
    specs = [s for s in ds.closed_box(resolution=4) if s.name != "Top"]
    specs = [ds.MeshSpec(s.name, s.vertices, s.faces, "Emit" if s.name == "Bottom" else "Wall")
             for s in specs]
    return ds.to_scene(specs, {"Wall": ((rho,) * 3, (0.0,) * 3), "Emit": ((0.0,) * 3, (1.0,) * 3)})


@pytest.mark.parametrize("solver", ["PROGRESSIVE", "GAUSS_SEIDEL", "JACOBI", "RAY_GATHER"])
def test_open_box_escape_matches_the_closed_form(solver):
    # Black walls: the light that escapes is the bottom's outer side (half the emission) plus
    # what its inner side sends straight through the open top: F(square → parallel square at
    # its side's distance) = 0.19982 (Howell C-11). Escaped = 0.5 + 0.5 × 0.19982.
    r = bake_scene(open_box(0.0), BakeSettings(solver=solver))
    assert r.report.escaped_fraction == pytest.approx(0.5 + 0.5 * 0.19982, abs=0.01)
    e = r.report.energy
    assert e["balance_error"] < 1e-3
    assert e["emitted_w"] == pytest.approx(np.pi * 2 * 1.0 * 1.0, rel=1e-6)   # 2 sides × 1 m²


@pytest.mark.parametrize("solver", ["PROGRESSIVE", "GAUSS_SEIDEL", "RAY_GATHER"])
def test_energy_balance_closes_in_an_open_bright_box(solver):
    # Emitted = absorbed + escaped + still unshot, within 1e-3 of the emitted power; a brighter
    # box absorbs less and lets more out.
    dull = bake_scene(open_box(0.3), BakeSettings(solver=solver)).report
    bright = bake_scene(open_box(0.9), BakeSettings(solver=solver)).report
    for rep in (dull, bright):
        e = rep.energy
        assert e["balance_error"] < 1e-3
        assert abs(e["emitted_w"] - e["absorbed_w"] - e["escaped_w"] - e["discretization_w"]
                   - e["unshot_w"]) < 1e-3 * e["emitted_w"]
        # The open box's elements catch what stays in it: little is lost between receivers.
        assert abs(e["discretization_w"]) < 0.02 * e["emitted_w"]
        assert e["absorbed_w"] > 0 and e["escaped_w"] > 0
    assert bright.escaped_fraction > dull.escaped_fraction


@pytest.mark.parametrize("solver", ["PROGRESSIVE", "GAUSS_SEIDEL", "RAY_GATHER"])
def test_error_estimate_bounds_the_error_of_an_early_stop(solver):
    # Stopped early (5 % unshot) the bake's error against a tightly converged one stays under
    # the error estimate it reports; the tight one reports a far smaller estimate.
    scene = bright_room(0.8)
    loose = bake_scene(scene, BakeSettings(solver=solver, unshot_threshold=0.05))
    tight = bake_scene(scene, BakeSettings(solver=solver, unshot_threshold=1e-4))
    err = rel_rmse(inner_corners(loose), inner_corners(tight))
    assert err <= loose.report.error_estimate, (err, loose.report.error_estimate)
    assert tight.report.error_estimate < 0.1 * loose.report.error_estimate


@pytest.mark.parametrize("solver", ["PROGRESSIVE", "GAUSS_SEIDEL", "RAY_GATHER"])
def test_shot_and_time_limits_stop_cleanly_with_a_warning(solver):
    scene = bright_room(0.95)
    r = bake_scene(scene, BakeSettings(solver=solver, max_shots=40, unshot_threshold=1e-4))
    assert np.isfinite(r.corner_radiance).all() and (r.corner_radiance >= 0).all()
    assert r.report.unshot_fraction > 1e-4
    assert any("limit" in w for w in r.report.warnings)
    t = bake_scene(scene, BakeSettings(solver=solver, max_seconds=1e-3, unshot_threshold=1e-4))
    assert np.isfinite(t.corner_radiance).all()
    assert any("limit" in w for w in t.report.warnings)


@pytest.mark.parametrize("solver", ["PROGRESSIVE", "GAUSS_SEIDEL", "RAY_GATHER"])
def test_progress_is_a_rising_fraction_with_an_eta(solver):
    seen = []
    r = bake_scene(bright_room(0.9), BakeSettings(solver=solver, unshot_threshold=1e-3),
                   progress=lambda f, m: seen.append((f, m)))
    fractions = [f for f, _ in seen]
    assert all(0.0 <= f <= 1.0 for f in fractions) and fractions[-1] == 1.0
    assert all(b >= a - 1e-9 for a, b in zip(fractions, fractions[1:])), fractions
    assert any("unshot" in m for _, m in seen)
    assert any("s left" in m for _, m in seen) or r.report.total_seconds < 1.0


def test_report_carries_the_convergence_figures():
    rep = bake_scene(bright_room(0.8), BakeSettings(solver="PROGRESSIVE")).report
    d = rep.as_dict()
    for key in ("unshot_fraction", "error_estimate", "energy", "shots", "iterations", "solver",
                "seconds", "escaped_fraction"):
        assert key in d, key
    assert d["shots"] > 0 and d["iterations"] > 0
    assert set(d["energy"]) == {"emitted_w", "absorbed_w", "escaped_w", "discretization_w",
                                "unshot_w", "balance_error"}
    for stage in ("hierarchy", "embree", "direct", "form_factors", "solve", "output"):
        assert stage in d["seconds"]
    assert 0 < d["error_estimate"] < 0.05


def test_ray_gather_carries_many_emitters_through_its_table(monkeypatch):
    # Past ANALYTIC_EMITTERS emitting patches RAY_GATHER gathers the emission through its ray
    # table instead of shooting each analytically (which would be quadratic): still the furnace
    # value, and the books still balance.
    from radiosity_baker.core import solver
    monkeypatch.setattr(solver, "ANALYTIC_EMITTERS", 0)
    r = bake_scene(furnace(0.5), BakeSettings(solver="RAY_GATHER", unshot_threshold=2e-4))
    assert r.report.shots == 0                       # no emitter shot analytically
    assert np.abs(inner_corners(r) * 0.5 - 1).max() < 1e-3
    assert r.report.energy["balance_error"] < 1e-3


def _office_with_its_lamp(resolution=2):
    from radiosity_baker.core import Lights
    from radiosity_baker.core.scene import POINT
    lamp = Lights.concat([dict(names="Lamp", kind=POINT, position=ds.OFFICE_LAMP["location"],
                               direction=(0.0, 0.0, -1.0), axis_u=(1.0, 0.0, 0.0),
                               axis_v=(0.0, 1.0, 0.0),
                               power=(ds.OFFICE_LAMP["energy"],) * 3)])
    return ds.to_scene(*ds.office(resolution), lamp)


def test_ray_gathering_shoots_a_lamp_shades_inside_as_progressive_refinement_does(monkeypatch):
    # The office's floor lamp: a bulb inside an open tube shade lights the shade's inside at
    # point-blank range, and that small, very bright surface lights the room. Through the ray
    # table it is a few hits among each receiver's rays — noise on every wall it lights; ray
    # gathering shoots it with analytic rows, as it does the emitters (and as progressive
    # refinement shoots everything), and the two solvers agree far more closely.
    # Measured: 5.4 % against 14.5 % without (each face's front, as Cycles bakes it).
    from radiosity_baker.core import solver
    scene = _office_with_its_lamp()
    front = dict(side_output="FRONT")
    ref = inner_corners(bake_scene(scene, BakeSettings(solver="PROGRESSIVE", visibility_samples=64,
                                                       **front)))
    shot = inner_corners(bake_scene(scene, BakeSettings(solver="RAY_GATHER", **front)))
    monkeypatch.setattr(solver, "_BRIGHT", np.inf)
    gathered = inner_corners(bake_scene(scene, BakeSettings(solver="RAY_GATHER", **front)))
    err_shot, err_gathered = rel_rmse(shot, ref), rel_rmse(gathered, ref)
    assert err_shot < 0.6 * err_gathered, (err_shot, err_gathered)
    assert err_shot < 0.08, err_shot


def test_ray_gathering_shoots_every_bounce_of_a_lamp_shades_inside():
    # The shade's inside sees its own other side: its second bounce is still some 25 × the
    # room's mean radiance. When only the first bounce went out through the analytic rows and
    # the table gathered the rest, every wall that sees into the shade had spots ±10 % apart
    # from one seed to the next. The rows now carry all of the shade's light, every sweep.
    # Two seeds at the default 16 samples: 1.5 % apart (5.4 % with the first bounce only).
    scene = _office_with_its_lamp()
    runs = [inner_corners(bake_scene(scene, BakeSettings(solver="RAY_GATHER", seed=seed,
                                                         side_output="FRONT")))
            for seed in (0, 1)]
    spread = rel_rmse(*runs)
    assert spread < 0.025, spread


def test_a_narrow_slot_is_dark_inside_as_in_cycles():
    # The office's luminaire housings hang 1 cm under the ceiling: light enters the slot at its
    # rims and dies within a few centimetres. Its coarse elements had every corner on a rim,
    # so their interpolation spread the rims' light over the slot: the ceiling's corners above
    # a housing, 10 cm in, came out 0.22 × the ceiling's mean (Cycles: 0.003). Elements facing
    # another surface across a gap under an eighth of their size are split before the solve
    # (pipeline._SLOT_RATIO): 0.017 ×.
    scene = _office_with_its_lamp(resolution=4)
    r = bake_scene(scene, BakeSettings(solver="RAY_GATHER", side_output="FRONT"))
    g = r.scene.geometry
    ceiling = np.flatnonzero(g.face_object == list(g.object_names).index("Ceiling"))
    pos = g.vertices[g.faces[ceiling]]                                    # (f, 4, 3)
    lum = r.corner_radiance[ceiling] @ LUMINANCE                          # (f, 4)
    real = g.faces[ceiling] >= 0
    inside = real & (np.abs(pos[..., 1] - 1.25) < 1e-6) & (pos[..., 0] > 1.95) & (pos[..., 0] < 3.05)
    assert inside.sum() == 20
    assert lum[inside].max() < 0.05 * lum[real].mean(), lum[inside].max() / lum[real].mean()


def _cornell_seed_spread():
    """(luminance relative RMSE between ray-gathering bakes of the Cornell box at seeds 0 and 1
    over every corner but the light's, the seed-1 bake's result) at the default 16 samples."""
    scene = ds.to_scene(ds.cornell_box(8), ds.CORNELL_MATERIALS)
    light = list(ds.CORNELL_MATERIALS).index("Light")
    runs = []
    for seed in (0, 1):
        r = bake_scene(scene, BakeSettings(solver="RAY_GATHER", seed=seed, side_output="FRONT"))
        g = r.scene.geometry
        keep = (g.faces >= 0) & (np.asarray(g.face_material) != light)[:, None]
        runs.append(r.corner_radiance[keep])
    return rel_rmse(*runs), r


def test_ray_gathering_casts_a_shifted_lattice_with_less_noise_than_jittered_strata(monkeypatch):
    # Every receiver's gather rays are one rank-1 lattice, shifted at random for each receiver
    # (randomised quasi-Monte Carlo): two seeds of the Cornell box at the default 16 samples
    # (256 rays) differ by 0.89 % (luminance RMSE over the corners, the light left out), where
    # jittered 16 × 16 strata differ by 1.46 % (1.7 % and 2.2 % before the tall block's
    # hot top under the light was shot with analytic rows, see _BRIGHT).
    from radiosity_baker.core import solver
    from radiosity_baker.core.formfactor import stratified_unit_square
    lattice, _ = _cornell_seed_spread()
    monkeypatch.setattr(solver, "_lattice", lambda n: stratified_unit_square(n, np.random.default_rng(n)))
    jittered, _ = _cornell_seed_spread()
    assert lattice < 0.75 * jittered, (lattice, jittered)


def test_ray_gathering_shoots_the_hot_top_of_a_block_under_a_ceiling_light(monkeypatch):
    # The tall block's top, 22 cm under the Cornell box's lamp, is lit 4-10 × the box's mean:
    # its first bounce goes out through analytic rows (_BRIGHT), not through the table's few hits
    # on it. Two seeds at the default 16 samples (luminance RMSE over the corners, the light left
    # out) measured 0.89 % apart with them shot, 1.7 % with them gathered (_BRIGHT 10, before).
    from radiosity_baker.core import solver
    chosen = []
    bright_patches = solver._bright_patches

    def spy(*args, **kwargs):
        chosen.append(bright_patches(*args, **kwargs))
        return chosen[-1]

    monkeypatch.setattr(solver, "_bright_patches", spy)
    shot, r = _cornell_seed_spread()
    g = r.scene.geometry
    objects = g.face_object[r.hierarchy.patch_face[chosen[-1]]]
    assert len(objects) and (objects == list(g.object_names).index("TallBlock")).all(), objects
    monkeypatch.setattr(solver, "_BRIGHT", 10.0)
    gathered, _ = _cornell_seed_spread()
    assert shot < 0.7 * gathered, (shot, gathered)


def test_ray_gathering_averages_a_few_rays_noise_over_neighbours_but_not_the_defaults(monkeypatch):
    # At a few rays a receiver the table's gathered light is mostly noise: it is averaged over
    # the neighbouring corners within 0.3 × the rays' harmonic mean distance at 64 rays, a
    # radius shrinking as 1 / rays. Against this solver at 4096 rays (another seed), the Cornell
    # box at 4 samples (64 rays) measured 1.60 % without, 1.29 % with (3.2 % and 2.0 % before
    # the tall block's hot top was shot with analytic rows); the mean kept to 0.1 %.
    # At the default 16 samples the radius reaches almost no neighbour (corners move 0.2 %).
    from radiosity_baker.core import solver
    scene = ds.to_scene(ds.cornell_box(8), ds.CORNELL_MATERIALS)
    light = list(ds.CORNELL_MATERIALS).index("Light")

    def luminance(samples, seed=1):
        r = bake_scene(scene, BakeSettings(solver="RAY_GATHER", seed=seed, side_output="FRONT",
                                           visibility_samples=samples))
        g = r.scene.geometry
        keep = (g.faces >= 0) & (np.asarray(g.face_material) != light)[:, None]
        return r.corner_radiance[keep] @ LUMINANCE

    def error(a, b):
        return float(np.sqrt(np.mean((a - b) ** 2)) / np.mean(b))

    ref = luminance(256, seed=0)
    few, default = luminance(4), luminance(16)
    monkeypatch.setattr(solver, "_SMOOTH_RADIUS", 0.0)
    few_plain, default_plain = luminance(4), luminance(16)
    print(f"4 samples: {error(few, ref):.4f} averaged, {error(few_plain, ref):.4f} not; "
          f"16 samples: corners moved {error(default, default_plain):.4f}")
    assert error(few, ref) < 0.85 * error(few_plain, ref)
    assert abs(few.mean() / few_plain.mean() - 1) < 2e-3
    assert error(default, default_plain) < 5e-3


def test_ray_gathering_sees_the_ceiling_over_a_two_sided_lamp_as_open_and_its_hot_spot_by_corner(
        monkeypatch):
    # The boxes' lamp hangs 10 cm under the ceiling and emits from both sides: the ceiling
    # right above it is a hot spot. (1) Its rays mostly meet the lamp's back, which is a light
    # seen from there, not the inside of an enclosure: it is open (measured 0.44 for its centre
    # corner before, which hid the hot spot's brightest corner from every gather ray). (2) The
    # hot spot shoots its first bounce with analytic rows whose entries carry coefficients on
    # the element's corners: where a floor corner sees three of an element's corners and the
    # lamp hides the fourth, that one takes a share well under the ¼ an element's mean gives it
    # (measured 0.04). On the bench's boxes, ray gathering at 64 samples: 2.14 % → 1.55 % off
    # Cycles.
    from radiosity_baker.core import solver
    got = {}
    openness = solver._Rows.ray_openness

    def spy(rows, receivers, rays, seed_salt=17):
        out = openness(rows, receivers, rays, seed_salt)
        got.update(rows=rows, receivers=receivers, open=out[0])
        return out

    monkeypatch.setattr(solver._Rows, "ray_openness", spy)
    scene = ds.to_scene(*ds.shadow_room(6, 6))
    bake_scene(scene, BakeSettings(solver="RAY_GATHER", side_output="FRONT"))
    rows = got["rows"]
    h = rows.h
    p, n = h.receiver_position[got["receivers"]], h.receiver_normal[got["receivers"]]
    above = (np.abs(p[:, :2] - 1.5).max(axis=1) < 0.13) & (p[:, 2] > 2.39) & (n[:, 2] < -0.5)
    assert above.sum() >= 9 and (got["open"][above] > 0.5).all(), got["open"][above]

    # A floor corner and an element of the hot spot of which it sees three corners, the lamp
    # hiding the fourth (the one nearer the lamp's axis).
    bright = rows.saved["ray_gather"]["secondary"]
    elements = np.flatnonzero(np.isin(h.element_patch, bright) & (h.element_nverts == 4))
    floor = np.flatnonzero((h.receiver_position[:, 2] < 1e-6) & (h.receiver_normal[:, 2] > 0.5))
    corners = h.receiver_position[h.element_vertices[elements]]                 # (e, 4, 3)
    inside = corners + 0.02 * (corners.mean(axis=1, keepdims=True) - corners)
    found = None
    for r in floor[::7]:
        org = np.repeat(rows.r_origin[[r]], 4 * len(elements), axis=0)
        seen = rows.caster.visible(org, rows._pull_back(org, inside.reshape(-1, 3)))
        seen = seen.reshape(-1, 4)
        one = np.flatnonzero(seen.sum(axis=1) == 3)
        if len(one):
            found = r, elements[one[0]], int(np.flatnonzero(~seen[one[0]])[0])
            break
    assert found is not None
    r, element, k = found
    row = rows.gather_rows(np.array([h.element_patch[element]]), np.array([r]), True)[0]
    assert len(row[0]) == 0 and element in row[4]          # entries on the corners only
    coef = row[5].reshape(-1, 4)[list(row[4]).index(element)]
    print(f"hidden corner's share {coef[k] / coef.sum():.3f} of {coef.sum():.5f}")
    assert coef.sum() > 0 and coef[k] < 0.21 * coef.sum()


def test_ray_gathering_hits_elements_in_their_own_scene_as_the_quadtree_finds_them(monkeypatch):
    # The gather rays are cast at a scene of the elements' own triangles where a face has
    # several: a hit names its element and (from Embree's barycentrics) its weights, with no
    # search of the face's quadtree. The same rays land on the same elements with the same
    # weights (bilinear on the Cornell box's trapezoid walls: Newton's inversion is exact), so
    # the bake is the one the search gives, to float32 rounding (a quad half's weights mapped
    # the wrong way round makes it 0.6 % off).
    from radiosity_baker.core import solver
    scene = ds.to_scene(ds.cornell_box(8), ds.CORNELL_MATERIALS)
    settings = BakeSettings(solver="RAY_GATHER", side_output="FRONT")
    built = []
    leaf_scene = solver._Rows.leaf_scene.func

    def spy(rows):
        got = leaf_scene(rows)
        built.append(got)
        return got

    monkeypatch.setattr(solver._Rows, "leaf_scene", property(spy))
    hits = bake_scene(scene, settings).corner_radiance
    assert built and built[0] is not None and (built[0][2] >= 0).any()
    monkeypatch.setattr(solver._Rows, "leaf_scene", property(lambda rows: None))
    searched = bake_scene(scene, settings).corner_radiance
    assert rel_rmse(hits, searched) < 1e-4, rel_rmse(hits, searched)      # measured 2e-6


@pytest.mark.parametrize("own_scene", [True, False])
def test_ray_gathering_weights_a_hit_on_either_side_by_where_it_lands(monkeypatch, own_scene):
    # A gather ray's hit spreads its weight over the corners of the element it lands in: those
    # corners' positions, so weighted, give back the point it hit — on a face's back as on its
    # front, in the elements' own scene and through the quadtree search. (A back's elements list
    # their corners the other way round, and its hits' weights once went to the mirrored
    # corners: up to 5 cm off on the Cornell floor's underside, whose elements are 3.5 cm.)
    from radiosity_baker.core import solver
    if not own_scene:
        monkeypatch.setattr(solver._Rows, "leaf_scene", property(lambda rows: None))
    made = []
    table = solver._Rows.ray_corner_table

    def spy(rows, *args, **kwargs):
        made.append(rows)
        return table(rows, *args, **kwargs)

    monkeypatch.setattr(solver._Rows, "ray_corner_table", spy)
    scene = ds.to_scene(ds.cornell_box(8), ds.CORNELL_MATERIALS)
    bake_scene(scene, BakeSettings(solver="RAY_GATHER", visibility_samples=1))
    rows = made[0]
    assert (np.diff(rows.h.face_elements) > 1).any()          # faces of several elements
    xy = np.random.default_rng(0).random((4000, 2)) * [0.55, -0.55]
    for z, dz, side in ((-0.5, 1.0, 1), (0.52, -1.0, 0)):       # the floor from below, from above
        org = np.column_stack([xy, np.full(len(xy), z)])
        dirs = np.tile(np.array([0.0, 0.0, dz], np.float32), (len(xy), 1))
        hit, t, face, s, element, col, wts = rows._hit_corners(org, dirs)
        assert len(hit) == len(xy) and (s == side).all()
        landed = org[hit] + dirs[hit] * t[:, None]
        spread = np.einsum("kc,kcj->kj", np.where(col >= 0, wts, 0.0),
                           rows.h.receiver_position[np.maximum(col, 0)])
        assert np.abs(spread - landed).max() < 1e-4, np.abs(spread - landed).max()


def test_ray_gathering_takes_the_direct_light_inside_elements_not_only_at_their_corners(
        monkeypatch):
    # A gather ray landing inside an element takes its corners' interpolation — and inside an
    # element the emitters' direct light is not that: under the Cornell box's light the floor's
    # hot spot bulges above the plane through its corners, so the light reflected from it to the
    # ceiling comes out too dark. Ray gathering adds each lit element's bubble × its centre's
    # direct light less the interpolation there. Against a bake of elements 0.0175 on a side (the
    # default here is 0.048; bubbles too), the ceiling's mean (lit only by reflected light): 0.14 %
    # short with bubbles, 0.53 % without (0.49 % and 0.88 % before the tall block's hot top was
    # shot with analytic rows, see _BRIGHT).
    from radiosity_baker.core import solver
    scene = ds.to_scene(ds.cornell_box(8), ds.CORNELL_MATERIALS)
    settings = BakeSettings(solver="RAY_GATHER", side_output="FRONT")

    def ceiling(settings):
        r = bake_scene(scene, settings)
        g = r.scene.geometry
        on = (g.face_object == list(g.object_names).index("Ceiling"))[:, None] & (g.faces >= 0)
        return (r.corner_radiance @ LUMINANCE)[on].mean()

    fine = ceiling(BakeSettings(solver="RAY_GATHER", side_output="FRONT", element_size=0.0175))
    bubbled = ceiling(settings) / fine
    monkeypatch.setattr(solver, "_BUBBLE_MAX_RAYS", 0)
    flat = ceiling(settings) / fine
    print(f"ceiling against elements of 0.0175 (default 0.048): {bubbled:.4f} with bubbles, "
          f"{flat:.4f} without")
    assert 1 - flat > 0.004 and abs(1 - bubbled) < 0.5 * (1 - flat)


def test_ray_gathering_shoots_bright_surfaces_alike_at_few_samples_and_many():
    # The boxes' ceiling over the lamp is a bright surface that ray gathering shoots with
    # analytic rows; at 16 samples its 4-element patches get 4 samples each — one probe an
    # element, which a pair half in the lamp's shadow kept unrefined — and the floor came out
    # 1.6 % darker than at 64 samples. Mixed pairs of those rows are refined at any count:
    # 0.38 % apart.
    scene = ds.to_scene(*ds.shadow_room(6, 6))
    g = scene.geometry

    def floor(samples):
        r = bake_scene(scene, BakeSettings(solver="RAY_GATHER", visibility_samples=samples,
                                           side_output="FRONT"))
        gg = r.scene.geometry
        on = (gg.face_object == list(gg.object_names).index("Floor"))[:, None] & (gg.faces >= 0)
        return (r.corner_radiance @ LUMINANCE)[on].mean()

    few, many = floor(16), floor(64)
    print(f"floor at 16 samples / at 64: {few / many:.4f}")
    assert abs(few / many - 1) < 0.005


def test_ray_gathering_lights_the_floor_beside_a_shelf_not_under_it():
    # The office's shelf stands on the floor's vertices (its side on x = 1.5): a floor vertex
    # there holds the corners of faces beside the shelf and of faces under it. Ray gathering
    # gathered once for all corners with one point and normal, from one of them — one under
    # the shelf: the floor beside it showed black at its edge (Cycles: 0.12–0.13, the office's
    # four worst corners). Corners that do not see each other (the shelf's side between
    # them) gather apart.
    specs, materials = ds.office()
    scene = ds.to_scene(specs, materials)
    result = bake_scene(scene, BakeSettings(solver="RAY_GATHER", side_output="FRONT"))
    g = scene.geometry
    floor = [k for k, s in enumerate(specs) if s.name == "Floor"][0]
    lum = result.corner_radiance @ LUMINANCE                                   # (F, 4)
    beside, under, next_out = [], [], []
    for f in np.flatnonzero(g.face_object == floor):
        idx = g.faces[f][g.faces[f] >= 0]
        centre = g.vertices[idx].mean(axis=0)
        for k, v in enumerate(idx):
            x, y, _ = g.vertices[v]
            if not 3.45 < y < 3.85:
                continue
            if abs(x - 1.5) < 1e-9:
                (beside if centre[0] > 1.5 else under).append(lum[f, k])
            elif abs(x - 1.75) < 1e-9:
                next_out.append(lum[f, k])
    beside, under, out = np.array(beside), np.array(under), np.mean(next_out)
    print(f"floor at the shelf: beside {beside.round(3)}, under {under.round(3)}, 25 cm out {out:.3f}")
    assert len(beside) >= 2 and len(under) >= 2
    assert (beside > 0.6 * out).all()
    assert (under < 0.1 * out).all()
