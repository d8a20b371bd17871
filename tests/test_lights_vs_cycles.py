"""Every Blender light type lighting a small room agrees with Cycles (direct + indirect).

Reference: a Cycles COMBINED bake of the same scene (tests/cycles_oracle.py), 128 samples per
texel, 10 texels per corner; its own noise is printed (two seeds) and stays far below the 5 %
tolerance the engine issue sets.
"""
import math

import numpy as np
import pytest

from conftest import corner_radiance, relative_rmse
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
