"""The three form-factor methods (hybrid, hemicube, Monte Carlo) against closed forms.

References: shared/docs/reference-data.md, which takes them from Howell, *A Catalog of Radiation
Heat Transfer Configuration Factors* (cases B-3, C-11, C-14, C-41) and from the sphere relations
listed there. Each test names its case and states its tolerance.
"""
import numpy as np
import pytest

from radiosity_baker.core.errors import InvalidSettingsError
from radiosity_baker.core.ffmethods import (METHODS, area_form_factors, source_triangles,
                                            strict_invariants)
from radiosity_baker.core.formfactor import point_polygon_form_factor, polygon_normals
from radiosity_baker.core.hemicube import hemicube_cells, hemicube_gather, local_frames

pytest.importorskip("embreex")
from radiosity_baker.core.raycast import RayCaster  # noqa: E402

HYBRID_REL = 1e-3  # bound for HYBRID on every closed form (measured ≤ 6e-6, the tables' rounding)


# --- closed forms (Howell; formulas as in shared/docs/reference-data.md) -------------------------

def howell_c11(a, b, c):
    """C-11: identical parallel directly opposed a×b rectangles at distance c."""
    X, Y = a / c, b / c
    return 2 / (np.pi * X * Y) * (
        np.log(np.sqrt((1 + X * X) * (1 + Y * Y) / (1 + X * X + Y * Y)))
        + X * np.sqrt(1 + Y * Y) * np.arctan(X / np.sqrt(1 + Y * Y))
        + Y * np.sqrt(1 + X * X) * np.arctan(Y / np.sqrt(1 + X * X))
        - X * np.arctan(X) - Y * np.arctan(Y))


def howell_c14(w, h, l):
    """C-14: w×l rectangle to h×l rectangle sharing the edge l at 90°."""
    W, H = w / l, h / l
    s = W * W + H * H
    log_arg = ((1 + W * W) * (1 + H * H) / (1 + s)
               * (W * W * (1 + s) / ((1 + W * W) * s)) ** (W * W)
               * (H * H * (1 + s) / ((1 + H * H) * s)) ** (H * H))
    return (W * np.arctan(1 / W) + H * np.arctan(1 / H) - np.sqrt(s) * np.arctan(1 / np.sqrt(s))
            + 0.25 * np.log(log_arg)) / (np.pi * W)


def howell_c41(r1, r2, a):
    """C-41: coaxial parallel disks of radii r1 (receiver) and r2 at distance a."""
    R1, R2 = r1 / a, r2 / a
    X = 1 + (1 + R2 * R2) / (R1 * R1)
    return 0.5 * (X - np.sqrt(X * X - 4 * (R2 / R1) ** 2))


def howell_b3(a, b, c):
    """B-3: point on the normal through a corner of an a×b rectangle at distance c."""
    A, B = a / c, b / c
    return (A / np.sqrt(1 + A * A) * np.arctan(B / np.sqrt(1 + A * A))
            + B / np.sqrt(1 + B * B) * np.arctan(A / np.sqrt(1 + B * B))) / (2 * np.pi)


# --- scenes ---------------------------------------------------------------------------------------

def rect(x0, y0, z, a, b, down=False):
    """An a×b rectangle in the plane z, facing +z (or −z when ``down``), as (4, 3)."""
    p = np.array([(x0, y0, z), (x0 + a, y0, z), (x0 + a, y0 + b, z), (x0, y0 + b, z)], float)
    return p[::-1].copy() if down else p


def parallel(a, b, c):
    """Howell C-11: receiver a×b at z=0 facing up, source above it at z=c facing down."""
    return rect(0, 0, 0, a, b)[None], rect(0, 0, c, a, b, down=True)[None]


def perpendicular(w, h, l):
    """Howell C-14: receiver w×l in z=0 facing +z, source h×l in x=0 facing +x; shared edge on y."""
    recv = rect(0, 0, 0, w, l)[None]
    src = np.array([[(0, 0, 0), (0, l, 0), (0, l, h), (0, 0, h)]], float)
    return recv, src


def disk_fan(r, z, n, up):
    """A disk of radius r in the plane z as a fan of n triangles (4th vertex repeats the first),
    its rim an n-gon scaled to the disk's area so the polygon-vs-disk error is second order."""
    r_poly = r * np.sqrt(2 * np.pi / (n * np.sin(2 * np.pi / n)))
    t = 2 * np.pi * np.arange(n + 1) / n
    rim = np.stack([r_poly * np.cos(t), r_poly * np.sin(t), np.full_like(t, z)], axis=1)
    centre = np.broadcast_to(np.array([0.0, 0.0, z]), (n, 3))
    tris = np.stack([centre, rim[:-1], rim[1:], centre], axis=1)
    return tris if up else tris[:, [0, 2, 1, 3]]


def disks(r1, r2, a, n=256):
    """Howell C-41. The receiver is one sector of disk 1: by symmetry every sector sees disk 2
    alike, so F(sector → disk 2) = F(disk 1 → disk 2)."""
    return disk_fan(r1, 0.0, n, True)[:1], disk_fan(r2, a, n, False)


def quads(x):
    return np.ones(len(x), bool)


def tris(x):
    return np.zeros(len(x), bool)


def total_ff(method, recv, src, caster=None, **kw):
    """F from the receiver(s) to all sources together (area-weighted over receivers)."""
    rq = np.array([not np.allclose(p[3], p[0]) for p in recv])
    sq_ = np.array([not np.allclose(p[3], p[0]) for p in src])
    F = area_form_factors(method, recv, rq, src, sq_, caster, **kw)
    area = polygon_normals(recv)[1]
    return float((area[:, None] * F).sum() / area.sum())


C11_CASES = [(1, 1, 1, 0.199825), (1, 1, 0.5, 0.415253), (1, 1, 2, 0.068590), (2, 1, 1, 0.285875)]
C14_CASES = [(1, 1, 1, 0.200044), (1, 2, 1, 0.232853)]
C41_CASES = [(1, 1, 1, 0.381966), (0.5, 0.5, 1, 0.171573), (1, 1, 0.5, 0.609612), (0.1, 0.2, 0.5, 0.133931)]
ALL_CASES = ([("C-11", parallel(*c[:3]), c[3]) for c in C11_CASES]
             + [("C-14", perpendicular(*c[:3]), c[3]) for c in C14_CASES]
             + [("C-41", disks(*c[:3]), c[3]) for c in C41_CASES])
CASE_IDS = [f"{name}-{i}" for i, (name, _, _) in enumerate(ALL_CASES)]


def test_closed_form_functions_reproduce_the_tabulated_values():
    # Howell C-11, C-14, C-41, B-3 as tabulated in reference-data.md (6 digits: abs 1e-6).
    for a, b, c, f in C11_CASES:
        assert howell_c11(a, b, c) == pytest.approx(f, abs=1e-6)
    for w, h, l, f in C14_CASES:
        assert howell_c14(w, h, l) == pytest.approx(f, abs=1e-6)
    for r1, r2, a, f in C41_CASES:
        assert howell_c41(r1, r2, a) == pytest.approx(f, abs=1e-6)
    for a, b, f in [(1, 1, 0.138532), (2, 1, 0.167375), (2, 2, 0.207757)]:
        assert howell_b3(a, b, 1.0) == pytest.approx(f, abs=1e-6)


# --- HYBRID ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("name,scene,ref", ALL_CASES, ids=CASE_IDS)
def test_hybrid_matches_closed_forms(name, scene, ref):
    # Howell C-11 / C-14 / C-41 (case in the id); 8×8 Gauss–Legendre, relative 1e-3.
    got = total_ff("HYBRID", *scene, order=8)
    err = got / ref - 1
    assert abs(err) < HYBRID_REL, f"HYBRID {name}: {got:.7f} vs {ref}, relative error {err:+.2e}"


@pytest.mark.parametrize("a,b,ref", [(1, 1, 0.138532), (2, 1, 0.167375), (2, 2, 0.207757)])
def test_point_kernel_matches_howell_b3(a, b, ref):
    # Howell B-3: point on the normal through a rectangle's corner at distance 1; relative 1e-5.
    got = point_polygon_form_factor(np.zeros((1, 3)), np.array([[0.0, 0, 1]]),
                                    rect(0, 0, 1, a, b)[None])[0]
    assert got == pytest.approx(ref, rel=1e-5)


@pytest.mark.parametrize("h", [0.2, 1.0, 2.0])
def test_point_on_sphere_to_inscribed_disk_is_cap_fraction(h):
    # Sphere relation (reference-data.md: inside a sphere F = A_j/(4πR²)). From a point ON the
    # sphere the cone through a rim that lies on the sphere meets the sphere exactly at the rim, so
    # F(point → planar disk) = F(point → cap) = 2πRh/(4πR²) = h/(2R), exact. The 256-gon inscribed
    # in the rim lies inside the disk and lacks 1 − (n/2π) sin(2π/n) = 1.0e-4 of its area, so it
    # must come out low by at most about that (checked: below, within 1.2× that deficit).
    R, n = 1.3, 256
    zc = R - h
    rho = np.sqrt(R * R - zc * zc)
    t = 2 * np.pi * np.arange(n) / n
    poly = np.stack([rho * np.cos(t), rho * np.sin(t), np.full_like(t, zc)], axis=1)
    deficit = 1 - n / (2 * np.pi) * np.sin(2 * np.pi / n)
    for theta in (0.0, 0.4, 0.8):                    # polar angle from the pole opposite the cap
        p = R * np.array([np.sin(theta), 0.0, -np.cos(theta)])
        got = point_polygon_form_factor(p[None], -p[None] / R, poly[None])[0]
        err = got / (h / (2 * R)) - 1
        assert -1.2 * deficit < err <= 0 and abs(err) < HYBRID_REL, (theta, err)


def icosphere(R, subdivisions):
    """Triangles (t, 4, 3) of a subdivided icosahedron inscribed in a sphere, facing inwards."""
    g = (1 + 5 ** 0.5) / 2
    verts = [np.array(v, float) / np.linalg.norm(v) for v in
             [(-1, g, 0), (1, g, 0), (-1, -g, 0), (1, -g, 0), (0, -1, g), (0, 1, g),
              (0, -1, -g), (0, 1, -g), (g, 0, -1), (g, 0, 1), (-g, 0, -1), (-g, 0, 1)]]
    faces = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
             (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
             (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    for _ in range(subdivisions):
        mids, new = {}, []

        def mid(i, j):
            key = (min(i, j), max(i, j))
            if key not in mids:
                m = verts[i] + verts[j]
                verts.append(m / np.linalg.norm(m))
                mids[key] = len(verts) - 1
            return mids[key]
        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            new += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = new
    tri = (R * np.array(verts))[np.array(faces)]
    tri = np.concatenate([tri, tri[:, :1]], axis=1)
    normal, _ = polygon_normals(tri)
    outward = np.einsum("ij,ij->i", normal, tri[:, :3].mean(axis=1)) > 0
    tri[outward] = tri[outward][:, [0, 2, 1, 0]]
    return tri


def test_faceted_sphere_rows_sum_to_one_and_reciprocity():
    # Closure (reference-data.md: Σ_j F_ij = 1 in a closed scene): every point inside a closed
    # convex polyhedron sees exactly its whole hemisphere, so rows sum to 1 to rounding whatever
    # the quadrature. Reciprocity is limited by Gauss–Legendre at shared edges whose dihedral angle
    # is not 90° (error ∝ order⁻⁴ there; measured 3e-4 at 8×8): tolerance 1e-3.
    tri = icosphere(1.3, 1)
    F = area_form_factors("HYBRID", tri, tris(tri), tri, tris(tri), order=8)
    worst = strict_invariants(F, polygon_normals(tri)[1], closed=True, tol=1e-3)
    assert worst["row_sum"] < 1e-9, worst


def test_faceted_sphere_matches_sphere_relation():
    # Reference-data.md: inside a sphere F_ij = A_j/(4πR²). Flat facets are not on the sphere:
    # a facet's normal differs from the sphere's by the order of half its angular size θ ≈ h/R
    # (h the longest edge), and F changes to first order in those tilts, so for facets over 60°
    # apart (no near field) we allow |F_ij/(A_j/4πR²) − 1| ≤ θ/2 (measured 0.22–0.24 θ at 1, 2
    # and 3 subdivisions: the error halves with each one, as θ does). Rows still sum to 1.
    R = 1.3
    tri = icosphere(R, 2)
    rows = np.arange(0, len(tri), 27)
    F = area_form_factors("HYBRID", tri[rows], tris(rows), tri, tris(tri), order=8)
    normal, area = polygon_normals(tri)
    sep = np.degrees(np.arccos(np.clip(normal[rows] @ normal.T, -1, 1)))
    err = F / (area[None] / (4 * np.pi * R * R)) - 1
    h = np.linalg.norm(tri[:, 1] - tri[:, 0], axis=1).max()
    far = sep > 60
    assert np.abs(err[far]).max() < 0.5 * h / R, (np.abs(err[far]).max(), h / R)
    np.testing.assert_allclose(F.sum(axis=1), 1.0, atol=1e-9)


def unit_cube_faces():
    """The 6 faces of the unit cube as (6, 4, 3), each wound to face the centre (a closed scene)."""
    faces = []
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        for at in (0.0, 1.0):
            f = np.zeros((4, 3))
            f[:, axis], f[:, u], f[:, v] = at, [0, 1, 1, 0], [0, 0, 1, 1]
            if polygon_normals(f[None])[0][0] @ (0.5 - f[0]) < 0:
                f = f[::-1].copy()
            faces.append(f)
    return np.array(faces)


def test_unit_cube_invariants_hybrid():
    # Reference-data.md: unit cube F_opposite + 4 F_adjacent = 1 (Howell C-11 0.199825 and C-14
    # 0.200044); strict mode: reciprocity (relative) and row sums to 1e-6.
    faces = unit_cube_faces()
    normal, area = polygon_normals(faces)
    assert (np.einsum("ij,ij->i", normal, faces.mean(axis=1) - 0.5) < 0).all()   # inwards
    F = area_form_factors("HYBRID", faces, quads(faces), faces, quads(faces), order=8)
    strict_invariants(F, area, closed=True, tol=1e-6)
    opposite = np.abs(normal @ normal.T + 1) < 1e-12
    adjacent = np.abs(normal @ normal.T) < 1e-12
    np.testing.assert_allclose(F[opposite], 0.199825, atol=1e-6)
    np.testing.assert_allclose(F[adjacent], 0.200044, atol=1e-6)
    np.testing.assert_allclose(np.diag(F), 0.0)


def test_strict_invariants_names_the_worst_pair():
    F = np.array([[0.0, 0.5], [0.5, 0.0]])
    strict_invariants(F, np.ones(2))
    with pytest.raises(AssertionError, match=r"pair \((0, 1|1, 0)\)"):
        strict_invariants(np.array([[0.0, 0.5], [0.6, 0.0]]), np.ones(2))
    with pytest.raises(AssertionError, match="row 0 sums to 0.5"):
        strict_invariants(F, np.ones(2), closed=True)
    with pytest.raises(AssertionError, match="negative"):
        strict_invariants(-F, np.ones(2))


# --- HEMICUBE -------------------------------------------------------------------------------------

def test_hemicube_cells():
    # Delta form factors (Cohen & Greenberg 1985) integrate cosθ/π over the hemisphere, = 1; the
    # midpoint rule's error falls as resolution⁻² (raw_sum − 1: 8.6e-3, 5.3e-4, 3.3e-5).
    prev = None
    for res in (8, 32, 128):
        cells = hemicube_cells(res)
        assert cells.directions.shape == (3 * res * res, 3) and cells.delta.shape == (3 * res * res,)
        np.testing.assert_allclose(np.linalg.norm(cells.directions, axis=1), 1.0)
        assert (cells.directions[:, 2] > 0).all() and (cells.delta > 0).all()
        assert cells.delta.sum() == pytest.approx(1.0, abs=1e-12)
        if prev is not None:
            assert abs(cells.raw_sum - 1) < abs(prev - 1) / 10
        prev = cells.raw_sum
    assert hemicube_cells(32) is hemicube_cells(32)
    for bad in (0, 3, 7, -2, 2.5):
        with pytest.raises(InvalidSettingsError):
            hemicube_cells(bad)


def test_local_frames_are_orthonormal_and_right_handed():
    rng = np.random.default_rng(1)
    n = np.concatenate([rng.normal(size=(50, 3)), np.eye(3), -np.eye(3),
                        [[1e-12, 0, 1], [0, -1e-9, -1], [1, 1, 1e-15]]])
    frames = local_frames(n)
    np.testing.assert_allclose(frames @ frames.transpose(0, 2, 1), np.broadcast_to(np.eye(3), frames.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(frames), 1.0, atol=1e-12)
    np.testing.assert_allclose(frames[:, 2], n / np.linalg.norm(n, axis=1)[:, None], atol=1e-12)


def test_hemicube_gather_sees_a_big_ceiling_whole():
    # A ceiling far larger than the hemicube's view catches every cell: F = 1 (Σ delta = 1).
    ceiling = rect(-1e3, -1e3, 1, 2e3, 2e3, down=True)[None]
    caster = RayCaster(source_triangles(ceiling, quads(ceiling))[0])
    origin, prim, F = hemicube_gather(np.zeros((3, 3)) + [0, 0, 0.5], np.tile([0.0, 0, 1], (3, 1)),
                                      caster, 16, 1e-6)
    np.testing.assert_array_equal(np.unique(origin), [0, 1, 2])
    assert set(prim) <= {0, 1}
    np.testing.assert_allclose(np.bincount(origin, weights=F), 1.0, atol=1e-12)
    caster.close()


@pytest.mark.parametrize("name,scene,ref", ALL_CASES, ids=CASE_IDS)
def test_hemicube_on_closed_forms(name, scene, ref):
    # Howell C-11 / C-14 / C-41. Hemicube error is reported here; bound 2 % at resolution 64 with
    # 4×4 hemicubes (aliasing; measured −0.97 % for squares 0.5 apart, ≤ 0.5 % elsewhere).
    got = total_ff("HEMICUBE", *scene, order=4, resolution=64)
    err = got / ref - 1
    assert abs(err) < 2e-2, f"HEMICUBE {name}: {got:.6f} vs {ref}, relative error {err:+.2e}"


@pytest.mark.parametrize("name,scene,ref", [("C-11", parallel(1, 1, 1), 0.199825),
                                            ("C-14", perpendicular(1, 1, 1), 0.200044)])
def test_hemicube_error_shrinks_with_resolution(name, scene, ref):
    # Howell C-11 / C-14 with 8×8 hemicubes, so the receiver quadrature (< 1e-6) leaves the
    # hemicube's own error: it must shrink 8 → 32 → 128 and be under 0.2 % at 128 (measured
    # 3.0e-2 → 1.3e-2 → 5.9e-4 parallel, 1.6e-2 → 1.2e-3 → 4.1e-4 perpendicular).
    errs = [abs(total_ff("HEMICUBE", *scene, order=8, resolution=res) / ref - 1) for res in (8, 32, 128)]
    assert errs[0] > errs[1] > errs[2] and errs[2] < 2e-3, f"HEMICUBE {name} errors {errs}"


def test_one_hemicube_measures_the_point_at_the_centroid():
    # One hemicube at the centroid measures F_dA→A there: reference-data.md gives 0.239456 for
    # the centre of a unit square at height 1, i.e. +19.8 % against the area value 0.199825 (C-11)
    # — the near-field error of one hemicube per patch. Resolution 128: within 0.1 %.
    got = total_ff("HEMICUBE", *parallel(1, 1, 1), order=1, resolution=128)
    assert got == pytest.approx(0.239456, rel=1e-3)


def test_hemicube_with_a_caster_needs_prim_source():
    recv, src = parallel(1, 1, 1)
    caster = RayCaster(source_triangles(src, quads(src))[0])
    with pytest.raises(ValueError, match="prim_source"):
        area_form_factors("HEMICUBE", recv, quads(recv), src, quads(src), caster)
    caster.close()


# --- MONTE_CARLO ----------------------------------------------------------------------------------

@pytest.mark.parametrize("name,scene,ref,samples,bound", [
    ("C-11", parallel(1, 1, 1), 0.199825, 64, 0.03),
    ("C-41", disks(1, 1, 1, n=64), howell_c41(1, 1, 1), 64, 0.03),
    ("C-14", perpendicular(1, 1, 1), 0.200044, 256, 0.08),
])
def test_monte_carlo_within_a_few_percent(name, scene, ref, samples, bound):
    # Howell C-11 / C-41 / C-14, seeded (rng 0). Bounds from 20 seeds: parallel squares at 64
    # samples σ = 0.56 %, worst 1.1 % → 3 %; disks σ = 0.1 %, worst 0.2 % → 3 %. Perpendicular
    # squares sharing an edge: the point-to-point kernel's variance is infinite there (1/r² at the
    # edge), so the error has heavy tails: at 256 samples σ = 1.9 %, worst of 20 seeds 4.9 % → 8 %.
    # (The 64-gon disk: its area-scaled rim is within 1e-6 of C-41 by HYBRID.)
    got = total_ff("MONTE_CARLO", *scene, samples=samples, rng=np.random.default_rng(0))
    err = got / ref - 1
    assert abs(err) < bound, f"MONTE_CARLO {name}: {got:.6f} vs {ref:.6f}, relative error {err:+.2e}"


def test_methods_validate_their_settings():
    recv, src = parallel(1, 1, 1)
    with pytest.raises(InvalidSettingsError):
        area_form_factors("RADIOSITY", recv, quads(recv), src, quads(src))
    with pytest.raises(InvalidSettingsError):
        area_form_factors("HYBRID", recv, quads(recv), src, quads(src), order=0)
    assert METHODS == ("HYBRID", "HEMICUBE", "MONTE_CARLO")


# --- occlusion ------------------------------------------------------------------------------------

def test_occlusion_by_a_blocker_halfway():
    # Parallel unit squares 1 apart (C-11, 0.199825 unoccluded) with a square blocker halfway
    # that covers the centre half of the gap (side 1/√2, half the area): HYBRID with a caster lies
    # strictly between 0 and the unoccluded value; a blocker wider than both gives exactly 0.
    # Cross-check (no closed form): HYBRID 16×16 with 64 rays per point, MONTE_CARLO 256² and
    # HEMICUBE 8×8 at 128 agree within 3 % (they gave 0.03965, 0.0396–0.0402 over seeds, 0.0398;
    # the penumbra makes the visibility discontinuous across the receiver, which is why Gauss–
    # Legendre needs more points here than unoccluded).
    recv, src = parallel(1, 1, 1)
    s = 2 ** -0.5
    unoccluded = total_ff("HYBRID", recv, src)
    for side, full in ((s, False), (3.0, True)):
        blocker = rect(0.5 - side / 2, 0.5 - side / 2, 0.5, side, side)[None]
        polys = np.concatenate([recv, src, blocker])
        triangles, prim_poly = source_triangles(polys, quads(polys))
        caster = RayCaster(triangles)
        got = total_ff("HYBRID", recv, src, caster)
        if full:
            assert got == 0.0
        else:
            assert 0 < got < 0.5 * unoccluded, (got, unoccluded)
            hybrid = total_ff("HYBRID", recv, src, caster, order=16, visibility_samples=64)
            mc = total_ff("MONTE_CARLO", recv, src, caster, samples=256)
            hc = total_ff("HEMICUBE", recv, src, caster, order=8, resolution=128,
                          prim_source=np.where(prim_poly == 1, 0, -1))
            assert mc == pytest.approx(hybrid, rel=0.03) and hc == pytest.approx(hybrid, rel=0.03), \
                (hybrid, mc, hc)
        caster.close()


def test_hybrid_casts_only_probes_for_clear_pairs():
    # Unoccluded pair with a caster: the 4 first-pass probes all pass, nothing more is cast and
    # the value is the unoccluded one (Howell C-11).
    recv, src = parallel(1, 1, 1)
    caster = RayCaster(source_triangles(src, quads(src))[0])
    caster.rays_cast = 0
    got = total_ff("HYBRID", recv, src, caster)
    assert caster.rays_cast == 4
    assert got == pytest.approx(0.199825, rel=HYBRID_REL)
    caster.close()


# --- RayCaster.intersect --------------------------------------------------------------------------

def test_intersect_closest_hit():
    low = rect(-1, -1, 1, 2, 2)
    high = rect(-1, -1, 2, 2, 2)
    triangles, _ = source_triangles(np.array([low, high]), quads([0, 0]))   # prims 0, 1 | 2, 3
    caster = RayCaster(triangles, threads=2)
    origins = np.array([[0.2, 0.1, 0.0], [0.2, 0.1, 1.5], [5.0, 5.0, 0.0], [0.3, -0.2, 3.0]])
    dirs = np.array([[0, 0, 3.0], [0, 0, 1], [0, 0, 1], [0, 0, -2]])
    prim, t = caster.intersect(origins, dirs)
    assert prim.dtype == np.int64 and t.dtype == np.float64
    assert np.isin(prim[0], [0, 2]) and np.isin(prim[1], [1, 3]) and prim[2] == -1
    assert np.isin(prim[3], [1, 3])
    np.testing.assert_allclose(t[[0, 1, 3]], [1.0, 0.5, 1.0], rtol=1e-6)
    assert t[2] == np.inf
    # A batch big enough to be split over the threads gives the same answers; rays are counted.
    caster.rays_cast = 0
    big = np.repeat(origins, 5000, axis=0)
    prim_big, t_big = caster.intersect(big, np.repeat(dirs, 5000, axis=0))
    assert caster.rays_cast == len(big)
    np.testing.assert_array_equal(prim_big, np.repeat(prim, 5000))
    np.testing.assert_array_equal(t_big, np.repeat(t, 5000))
    # visible() is unchanged: blocked by the low square, free beside it, also when threaded.
    assert caster.visible(origins[[0, 2]], origins[[0, 2]] + [0, 0, 1.5]).tolist() == [False, True]
    seen = caster.visible(np.repeat(origins[[0, 2]], 5000, axis=0),
                          np.repeat(origins[[0, 2]] + [0, 0, 1.5], 5000, axis=0))
    np.testing.assert_array_equal(seen, np.repeat([False, True], 5000))
    caster.close()
