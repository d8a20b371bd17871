"""Rows over many receivers first look at what their shooter can see (depth maps from five
points on it): the receivers behind walls get no form factor and no rays, and what that leaves
out of the rows is a sliver of what they carry."""
import copy

import numpy as np
import pytest

from radiosity_baker.core import BakeSettings
from radiosity_baker.core import demo_scenes as ds
from radiosity_baker.core import solver as solver_mod
from radiosity_baker.core.pipeline import bake_steps
from radiosity_baker.core.steps import drive


@pytest.fixture(scope="module")
def rows():
    # Three rooms in a row, joined by doors in line: a lamp sees into its neighbours.
    scene = ds.to_scene(*ds.floor_plan(rooms=(1, 3), cell=0.5))
    r = drive(bake_steps(scene, BakeSettings(solver="RAY_GATHER", visibility_samples=4),
                         keep_cache=True))
    yield r.cache.rows
    r.cache.close()


def _row_sums(got, R):
    acc = np.zeros(R)
    for r in got:
        far = r[2] if r[2].ndim == 1 else r[2].reshape(len(r[0]), -1).sum(axis=1)
        acc += np.bincount(r[0], far, minlength=R)
        acc += np.bincount(r[3], r[5].reshape(-1, 4).sum(axis=1), minlength=R)
    return acc


def _rows_and_pairs(rows, patches, corners, cull, monkeypatch):
    monkeypatch.setattr(solver_mod, "_REACH_MIN", 0 if cull else 1 << 62)
    state = copy.deepcopy(rows.rng.bit_generator.state)
    pairs = []
    ppff = solver_mod.point_polygon_form_factor
    monkeypatch.setattr(solver_mod, "point_polygon_form_factor",
                        lambda p, *a: pairs.append(len(p)) or ppff(p, *a))
    got = rows.gather_rows(patches, None, corners)
    rows.rng.bit_generator.state = state
    return got, sum(pairs)


@pytest.mark.parametrize("corners", [False, True])
def test_the_lamps_rows_skip_what_is_behind_walls(rows, corners, monkeypatch):
    h = rows.h
    lamps = np.flatnonzero(h.patch_emission.max(axis=1) > 0)[:16]
    culled, pairs_culled = _rows_and_pairs(rows, lamps, corners, True, monkeypatch)
    full, pairs_full = _rows_and_pairs(rows, lamps, corners, False, monkeypatch)
    # The rooms beyond the doors' line of sight cost nothing: no form factor, no rays.
    assert pairs_culled < 0.7 * pairs_full, (pairs_culled, pairs_full)
    # What the full rows hold beyond the maps' reach: under 0.05 % of their form factors.
    maps = rows._reach_maps(lamps)
    total = lost = 0.0
    for j, r in enumerate(full):
        rr = np.concatenate([r[0], r[3]]).astype(np.int64)
        far = r[2] if r[2].ndim == 1 else r[2].reshape(len(r[0]), -1).sum(axis=1)
        vv = np.concatenate([far, r[5].reshape(-1, 4).sum(axis=1)])
        near = np.isin(rr, rows._near_voxels(maps, rr))
        seen = near & rows._in_reach(maps, lamps, rr, np.full(len(rr), j))
        total += vv.sum()
        lost += vv[~seen].sum()
    assert total > 0
    assert lost < 5e-4 * total, lost / total
    # And the culled rows carry what the full ones do, to their probes' noise.
    a, b = _row_sums(culled, h.n_receivers), _row_sums(full, h.n_receivers)
    assert abs(a.sum() - b.sum()) < 2e-3 * b.sum()


def test_elements_close_to_a_bulb_are_split_before_the_solve():
    # A bulb (r = 5 cm) 16 cm above a floor of 0.25 m elements: its irradiance (cos θ / d²)
    # bulges between corners that far apart; elements within reach are split until they are
    # no larger than half their distance to the bulb (or at the grid's depth), far ones never.
    from radiosity_baker.core import pipeline
    from radiosity_baker.core.scene import POINT, Lights

    specs, mats = ds.shadow_room(12, 4)
    bulb = Lights.concat([dict(names="Bulb", kind=POINT, position=(0.5, 0.5, 0.16),
                               direction=(0, 0, -1), axis_u=(1, 0, 0), axis_v=(0, 1, 0),
                               power=(20.0,) * 3, radius=0.05, soft_falloff=1.0)])
    scene = ds.to_scene(specs, mats, bulb)
    r = drive(bake_steps(scene, BakeSettings(solver="RAY_GATHER", visibility_samples=4),
                         keep_cache=True))
    try:
        h = r.cache.hierarchy
        E0 = h.n_elements // 2
        pos = h.receiver_position[h.element_vertices[:E0]]
        centre = pos.mean(axis=1)
        d = np.linalg.norm(centre - (0.5, 0.5, 0.16), axis=1) - 0.05
        size = np.sqrt(h.element_area[:E0])
        floor = np.abs(centre[:, 2]) < 1e-6
        close = floor & (d < 0.3)
        assert close.sum() > 20
        at_depth = h.leaves.level[:E0] >= h.grid.depth
        ok = (size <= pipeline._LIGHT_NEAR_RATIO * d + 1e-9) | at_depth
        assert ok[close].all(), (size[close & ~ok], d[close & ~ok])
        # Far from the bulb the floor keeps its elements: twice the size of those under it.
        far = floor & (d > 1.0)
        assert np.median(size[far]) >= 2 * np.median(size[floor & (d < 0.15)])
    finally:
        r.cache.close()
