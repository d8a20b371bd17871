"""Point-to-polygon form factors against closed forms (shared/docs/reference-data.md)."""
import numpy as np
import pytest

from radiosity_baker.core.formfactor import point_polygon_form_factor

UP = np.array([[0.0, 0.0, 1.0]])


def ff(p, n, poly):
    return float(point_polygon_form_factor(np.array([p], float), np.array([n], float),
                                           np.array([poly], float))[0])


def test_point_under_square_corner_and_centre():
    # Baum, Rushmeier, Winget 1989 / Howell B-3: 0.138532 (corner), 0.239456 (centre); rel 1e-6.
    sq = [(0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)]
    assert ff((0, 0, 0), (0, 0, 1), sq) == pytest.approx(0.138532, rel=1e-5)
    assert ff((0.5, 0.5, 0), (0, 0, 1), sq) == pytest.approx(0.239456, rel=1e-5)


@pytest.mark.parametrize("a,b,c,expected", [(1, 1, 1, 0.138532), (2, 1, 1, 0.167375), (2, 2, 1, 0.207757)])
def test_howell_b3_rectangle_corner(a, b, c, expected):
    # Howell B-3, point on the normal through a corner of an a×b rectangle at distance c.
    rect = [(0, 0, c), (a, 0, c), (a, b, c), (0, b, c)]
    assert ff((0, 0, 0), (0, 0, 1), rect) == pytest.approx(expected, rel=1e-5)


def test_winding_does_not_matter():
    sq = [(0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)]
    assert ff((0.2, 0.3, 0), (0, 0, 1), sq) == pytest.approx(ff((0.2, 0.3, 0), (0, 0, 1), sq[::-1]), rel=1e-12)


def test_disk_on_axis():
    # Point on the axis of a parallel disk: r²/(r²+h²); a 720-gon stands in for the disk (1e-4).
    r, h = 0.7, 1.3
    t = np.linspace(0, 2 * np.pi, 721)[:-1]
    poly = np.stack([r * np.cos(t), r * np.sin(t), np.full_like(t, h)], axis=1)
    got = float(point_polygon_form_factor(np.zeros((1, 3)), UP, poly[None])[0])
    assert got == pytest.approx(r * r / (r * r + h * h), rel=1e-4)


def test_clipping_to_the_tangent_plane():
    # A square standing half below the receiver's horizon: only the upper half counts, so the
    # result equals the form factor of the upper half alone (Lambert's formula needs the polygon
    # in front of the tangent plane; the clip must add the closing edge in the plane).
    full = [(2, -1, -1), (2, 1, -1), (2, 1, 1), (2, -1, 1)]
    upper = [(2, -1, 0), (2, 1, 0), (2, 1, 1), (2, -1, 1)]
    p, n = (0, 0, 0), (0, 0, 1)
    assert ff(p, n, full) == pytest.approx(ff(p, n, upper), rel=1e-12)
    assert ff(p, n, full) > 0


def test_polygon_behind_is_zero_and_coplanar_is_zero():
    assert ff((0, 0, 0), (0, 0, 1), [(0, 0, -1), (1, 0, -1), (1, 1, -1), (0, 1, -1)]) == 0.0
    assert ff((0, 0, 0), (0, 0, 1), [(1, 0, 0), (2, 0, 0), (2, 1, 0), (1, 1, 0)]) == 0.0


def _gauss_area_ff(recv_corner, recv_u, recv_v, n, poly, order=8):
    x, w = np.polynomial.legendre.leggauss(order)
    x = 0.5 * (x + 1)
    w = 0.5 * w
    uu, vv = np.meshgrid(x, x)
    ww = np.outer(w, w).ravel()
    pts = recv_corner + uu.ravel()[:, None] * recv_u + vv.ravel()[:, None] * recv_v
    f = point_polygon_form_factor(pts, np.repeat(np.array([n], float), len(pts), 0),
                                  np.repeat(np.array([poly], float), len(pts), 0))
    return float((f * ww).sum())


def test_area_to_area_parallel_squares_howell_c11():
    # Howell C-11: unit squares 1 apart: 0.199825 (Gauss–Legendre 8×8 converges to ~1e-11).
    got = _gauss_area_ff(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), (0, 0, 1),
                         [(0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)])
    assert got == pytest.approx(0.199825, abs=2e-6)


def test_area_to_area_perpendicular_sharing_an_edge_howell_c14():
    # Howell C-14: unit squares at 90° sharing an edge: 0.200044 (edge singularity integrable).
    got = _gauss_area_ff(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), (0, 0, 1),
                         [(0, 0, 0), (1, 0, 0), (1, 0, 1), (0, 0, 1)], order=24)
    assert got == pytest.approx(0.200044, rel=2e-3)
