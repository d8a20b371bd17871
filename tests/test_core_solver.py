"""The engine without Blender: furnace, energy, invariants, validation messages."""
import dataclasses

import numpy as np
import pytest

from radiosity_baker.core import BakeSettings, bake_scene
from radiosity_baker.core import demo_scenes as ds
from radiosity_baker.core.errors import InvalidGeometryError, InvalidSettingsError, NoLightError
from radiosity_baker.core.scene import Materials, validate


def furnace(rho, le=1.0, resolution=3):
    return ds.to_scene(ds.closed_box(resolution=resolution), {"Box": ((rho,) * 3, (le,) * 3)})


@pytest.mark.parametrize("rho", [0.5, 0.9])
def test_white_furnace_every_corner(rho):
    # White furnace (reference-data.md): closed box, uniform Le and ρ → Le/(1−ρ) everywhere.
    # The engine issue asks 0.5 % at ρ = 0.9 with the default stop at 1 % unshot.
    result = bake_scene(furnace(rho), BakeSettings(strict=True))
    corners = result.corner_radiance[result.scene.geometry.faces >= 0]
    assert np.allclose(corners, 1.0 / (1.0 - rho), rtol=5e-3)
    assert result.report.unshot_fraction <= 0.01
    assert (result.face_side == 0).all()   # inward normals: the front side is shown


def test_furnace_converges_tighter_with_lower_threshold():
    loose = bake_scene(furnace(0.9), BakeSettings(unshot_threshold=0.05))
    tight = bake_scene(furnace(0.9), BakeSettings(unshot_threshold=0.001))
    err = lambda r: np.abs(r.corner_radiance[r.scene.geometry.faces >= 0] - 10.0).max()
    assert err(tight) < err(loose)
    assert err(tight) < 0.01


def test_open_box_loses_energy_through_the_opening():
    specs = [s for s in ds.closed_box(resolution=3) if s.name != "Top"]
    scene = ds.to_scene(specs, {"Box": ((0.5,) * 3, (1.0,) * 3)})
    r = bake_scene(scene)
    # Half of the outer sides' emission plus the opening: a good part of the power escapes.
    assert 0.3 < r.report.escaped_fraction < 0.9
    corners = r.corner_radiance[r.scene.geometry.faces >= 0]
    assert (corners < 2.0).all() and (corners > 1.0).all()


def test_cornell_box_core_is_deterministic_and_finite():
    scene = ds.to_scene(ds.cornell_box(4), ds.CORNELL_MATERIALS)
    a = bake_scene(scene, BakeSettings(seed=3))
    b = bake_scene(scene, BakeSettings(seed=3))
    assert np.array_equal(a.corner_radiance, b.corner_radiance)
    assert np.isfinite(a.corner_radiance).all() and (a.corner_radiance >= 0).all()


def _one_quad_scene(vertices, emission=(1.0, 1.0, 1.0)):
    specs = [ds.MeshSpec("Plane", np.asarray(vertices, float), np.array([[0, 1, 2, 3]]), "M")]
    return ds.to_scene(specs, {"M": ((0.5,) * 3, emission)})


def test_nan_vertex_names_the_object():
    scene = _one_quad_scene([(0, 0, 0), (1, 0, 0), (1, np.nan, 0), (0, 1, 0)])
    with pytest.raises(InvalidGeometryError, match="'Plane'.*NaN"):
        bake_scene(scene)


def test_zero_area_faces_name_the_object_or_are_skipped():
    specs = [ds.MeshSpec("Good", *ds.grid_quad([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], 1, 1), "M"),
             ds.MeshSpec("Flat", np.zeros((4, 3)), np.array([[0, 1, 2, 3]]), "M")]
    scene = ds.to_scene(specs, {"M": ((0.5,) * 3, (1.0,) * 3)})
    with pytest.raises(InvalidGeometryError, match="Zero-area faces in 'Flat'"):
        bake_scene(scene)
    r = bake_scene(scene, BakeSettings(skip_degenerate=True))
    assert any("Skipped zero-area faces in 'Flat'" in w for w in r.report.warnings)


def test_no_emitter_is_refused():
    with pytest.raises(NoLightError, match="Nothing emits light"):
        bake_scene(_one_quad_scene([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], emission=(0, 0, 0)))


def test_settings_are_checked():
    with pytest.raises(InvalidSettingsError, match="unshot_threshold"):
        BakeSettings(unshot_threshold=0.0)
    with pytest.raises(InvalidSettingsError, match="Unknown setting"):
        BakeSettings.from_kwargs(element_sise=0.1)


def test_progress_and_cancel_callables():
    from radiosity_baker.core.errors import BakeCancelled
    seen = []
    bake_scene(furnace(0.5), progress=lambda f, m: seen.append(f))
    assert seen and all(0.0 <= f <= 1.0 for f in seen) and seen[-1] > 0.9
    with pytest.raises(BakeCancelled):
        bake_scene(furnace(0.5), should_cancel=lambda: True)


@pytest.mark.parametrize("rho, tau, why", [
    ((0.5, 0.6, 0.5), (0.2, 0.4, 0.2), "reflectance \\+ transmittance ≥ 1"),
    ((0.5, 0.5, 0.5), (0.2, -0.1, 0.2), "negative")])
def test_scattering_materials_out_of_range_are_refused_by_name(rho, tau, why):
    # Halved and made positive, the colours are valid; as given, one band is out of range.
    scene = _one_quad_scene([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)])
    ok = Materials(("Shade",), np.array([rho]) * 0.5, scene.materials.emission, np.abs([tau]) * 0.5)
    validate(dataclasses.replace(scene, materials=ok))
    bad = Materials(("Shade",), np.array([rho]), scene.materials.emission, np.array([tau]))
    with pytest.raises(InvalidGeometryError, match=f"'Shade'.*{why}"):
        validate(dataclasses.replace(scene, materials=bad))


@pytest.mark.parametrize("method,rtol", [("HYBRID", 5e-3), ("MONTE_CARLO", 5e-3), ("HEMICUBE", 0.25)])
def test_furnace_with_every_form_factor_method(method, rtol):
    # White furnace (reference-data.md) with each method inside the solver, strict invariants on
    # (unshot power never rises, no shot lands more than it sent): Le/(1−ρ) = 5 at ρ = 0.8.
    # Hybrid and Monte Carlo (ray casting from each receiver: its row sums to 1 in a closed box)
    # hold every corner within 0.5 %. The hemicube conserves the power (its delta form factors
    # sum to 1) but one hemicube per patch misjudges receivers next to the patch — the box's
    # corners come out up to 21 % low at resolution 32 (measured), its known near-field failing.
    # Plain shooting: the monotone invariants are only asserted without overshooting.
    result = bake_scene(furnace(0.8), BakeSettings(strict=True, form_factor_method=method,
                                                   hemicube_resolution=32, solver="PROGRESSIVE",
                                                   overshoot=False))
    corners = result.corner_radiance[result.scene.geometry.faces >= 0]
    assert np.allclose(corners, 5.0, rtol=rtol), (corners.min(), corners.max())
    h = result.hierarchy
    E0 = h.n_elements // 2
    element = result.solution.receiver_radiance[h.element_vertices[:E0]].mean(axis=1)
    mean = (h.element_area[:E0, None] * element).sum(0) / h.element_area[:E0].sum()
    assert np.allclose(mean, 5.0, rtol=0.01 if method == "HEMICUBE" else 1e-3)


def test_pairs_known_unoccluded_cast_no_rays():
    # Baum et al. 1989: no visibility samples where a pair is known unoccluded. In an empty
    # convex room nothing stands between any two walls, so the solve casts no shadow ray at all;
    # a block inside brings the rays back for the pairs it may stand between.
    empty = bake_scene(furnace(0.5), BakeSettings(strict=True))
    # (Only the escape probes are cast, a fixed number per patch, and the narrow-slot probes
    # along each element's normal before the solve, five an element.)
    slot_probes = 5 * (empty.hierarchy.n_elements // 2)
    assert empty.report.rays == empty.solution.escape_rays + slot_probes
    assert empty.report.rays_skipped > 0
    specs = ds.closed_box(resolution=3) + [ds._box_on_floor("Block", -0.2, -0.2, 0.2, 0.2, 0.3)]
    specs[-1] = ds.MeshSpec("Block", specs[-1].vertices - [0, 0, 0.5], specs[-1].faces, "Box")
    blocked = bake_scene(ds.to_scene(specs, {"Box": ((0.5,) * 3, (1.0,) * 3)}))
    assert blocked.report.rays > 0


@pytest.mark.parametrize("apex_deg,rtol", [(10.0, 0.02), (30.0, 0.005)])
def test_furnace_in_a_sharp_wedge(apex_deg, rtol):
    # Near-field exactness: faces that share an edge at a grazing angle must neither blow up nor
    # leak. A closed prism whose cross-section has a sharp apex, uniform Le and ρ: the white
    # furnace (reference-data.md) gives Le/(1−ρ) at every corner, the apex edge included (the
    # 10° apex corner comes out 1.5 % low: measured, the bound says so).
    a = np.radians(apex_deg)
    L, W = 1.0, 0.6
    apex = np.array([0.0, 0.0])
    p1 = np.array([W * np.cos(a / 2), -W * np.sin(a / 2)])
    p2 = np.array([W * np.cos(a / 2), W * np.sin(a / 2)])
    def quad(q0, q1):   # a side from profile edge q0→q1, extruded along z, facing inward
        return [(*q0, 0.0), (*q1, 0.0), (*q1, L), (*q0, L)]
    sides = [quad(p1, apex), quad(apex, p2), quad(p2, p1)]
    specs = [ds.MeshSpec(f"S{k}", *ds.grid_quad(c, 4, 4), "M") for k, c in enumerate(sides)]
    tri = lambda z, order: np.array([(*apex, z), (*p1, z), (*p2, z)])[order]
    for k, (z, order) in enumerate(((0.0, [0, 1, 2]), (L, [0, 2, 1]))):
        specs.append(ds.MeshSpec(f"Cap{k}", tri(z, order), np.array([[0, 1, 2, -1]]), "M"))
    scene = ds.to_scene(specs, {"M": ((0.5,) * 3, (1.0,) * 3)})
    # Inward normals: the prism's centroid is in front of every face.
    centre = scene.geometry.vertices.mean(axis=0)
    n, _ = scene.geometry.face_normals_and_areas()
    assert (np.einsum("ij,ij->i", centre - scene.geometry.corners()[:, 0], n) > 0).all()
    result = bake_scene(scene, BakeSettings(strict=True, unshot_threshold=0.002))
    corners = result.corner_radiance[result.scene.geometry.faces >= 0]
    assert np.allclose(corners, 2.0, rtol=rtol), (corners.min(), corners.max())


def test_sum_by_key_and_wrapped_match_numpy():
    # The gather table's dedupe (one sort of packed keys) against np.unique + bincount, and the
    # shifts' wrap against % 1.0 — exactly, including keys too wide to pack.
    from radiosity_baker.core.solver import _sum_by_key, _wrapped
    rng = np.random.default_rng(3)
    for n, high in ((0, 1), (1, 5), (5000, 40), (5000, 1 << 50)):
        key = rng.integers(0, high, n).astype(np.int64)
        val = rng.random(n)
        k, s = _sum_by_key(key, val)
        k0, inv = np.unique(key, return_inverse=True)
        assert np.array_equal(k, k0)
        assert np.allclose(s, np.bincount(inv.ravel(), val, minlength=len(k0)), rtol=1e-12)
    x = rng.random((1000, 2)) + rng.random((1000, 2))
    assert np.array_equal(_wrapped(x.copy()), x % 1.0)
    x32 = (rng.random((1000, 2)) + rng.random((1000, 2))).astype(np.float32)
    assert np.array_equal(_wrapped(x32.copy()), x32 % np.float32(1.0))
