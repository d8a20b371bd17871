"""Ray gathering's bright surfaces (a lamp shade's inside, ~25 × the room's light) are lights in
all but name: what a wall beside the lamp gets of them hangs on how much of the shade's inside it
sees past the rim, and their rows must find that as an emitter's rows find a light's penumbra —
not take a pair as wholly hidden (or lit) because its few probe rays agreed."""
import numpy as np
import pytest

from conftest import baked_office_core
from radiosity_baker.core import demo_scenes as ds
from radiosity_baker.core.formfactor import move_toward, point_polygon_form_factor
from radiosity_baker.core.hierarchy import bilinear_weights


@pytest.fixture(scope="module")
def office():
    scene, r = baked_office_core(16)
    yield scene, r
    r.cache.close()


def _exact_rows(rows, receivers, elements, n=8):
    """(r,) Σ over ``elements`` of the form factor each receiver sees of them, occlusion
    included: each element cut into n × n cells, each cell's analytic form factor × whether the
    receiver sees the cell's centre, from the side the element shoots from (its own normal's)."""
    h = rows.h
    poly = rows.element_polygon[elements]                                   # (e, 4, 3)
    n_e = np.repeat(h.receiver_normal[h.element_vertices[elements, 0]], n * n, axis=0)
    s = np.arange(n + 1) / n

    def corner(a, b):
        """Corner weights (4,) of the lattice point (s[a], s[b]) of the element's unit square."""
        return bilinear_weights(np.full(1, s[a]), np.full(1, s[b]))[0]

    cells = np.array([[corner(i, j), corner(i + 1, j), corner(i + 1, j + 1), corner(i, j + 1)]
                      for i in range(n) for j in range(n)])                 # (c, 4, 4)
    sub = np.einsum("cvk,ekj->ecvj", cells, poly).reshape(-1, 4, 3)         # (e·c, 4, 3)
    centre = sub.mean(axis=1)
    out = np.zeros(len(receivers))
    for i, r in enumerate(receivers):
        p = np.broadcast_to(rows.r_point[r], centre.shape)
        nrm = np.broadcast_to(rows.r_normal[r], centre.shape)
        f = point_polygon_form_factor(np.ascontiguousarray(p), np.ascontiguousarray(nrm), sub)
        front = np.einsum("cj,cj->c", rows.r_point[r] - centre, n_e) > 0
        live = np.flatnonzero((f > 0) & front)
        org = np.broadcast_to(rows.r_origin[r], (len(live), 3))
        seen = rows.caster.visible(np.ascontiguousarray(org),
                                   move_toward(centre[live], org, rows.offset))
        out[i] = f[live][seen].sum()
    return out


def test_a_wall_beside_the_lamp_sees_as_much_of_the_shade_as_it_does(office):
    scene, r = office
    h, rows = r.hierarchy, r.cache.rows
    saved = rows.saved["ray_gather"]
    second = set(int(p) for p in saved["secondary"])
    shade = np.flatnonzero(np.isin(h.element_patch, list(second)))
    lamp = np.asarray(ds.OFFICE_LAMP["location"])
    # What each receiver of the bright rows gets of them: the sum of its entries' coefficients.
    got = {}
    for p in second:
        f_recv, _, f_val, n_recv, _, n_val = saved["rows"][p]
        near = n_val.sum(axis=1) if n_val.ndim > 1 else n_val
        for recv, val in ((f_recv, f_val), (n_recv, near)):
            for k, v in zip(recv.tolist(), val.tolist()):
                got[k] = got.get(k, 0.0) + v
    # The walls within a metre of the lamp, where the shade's inside shows past its rim.
    recv = np.array(sorted(got), np.int64)
    near = np.linalg.norm(rows.r_point[recv] - lamp, axis=1)
    wall = recv[(near > 0.3) & (near < 1.0) & (np.abs(rows.r_normal[recv, 2]) < 0.1)]
    assert len(wall) >= 30
    ours = np.array([got[k] for k in wall.tolist()])
    exact = _exact_rows(rows, wall, shade)
    err = np.sqrt(np.mean((ours - exact) ** 2)) / exact.mean()
    bias = ours.sum() / exact.sum() - 1.0
    print(f"{len(wall)} receivers: relative RMSE {err:.4f}, bias {bias:+.4f}")
    # Measured: 0.6 % with the emitters' refinement, 3.5 % when pairs whose probes agreed were
    # taken whole (the bias is small either way: a sliver missed here, one taken whole there).
    assert err < 0.015 and abs(bias) < 0.005
