"""Files as users make them (issue 31): each ends with the right light or one clear message,
the .blend as it was.

Each test builds its file the way a user would — the demo's own baked output opened again,
objects hidden with the eye icon, a white room — and saves and reopens it where a user would,
so that nothing of the session (the relight cache) carries the answer.
"""
import bpy
import numpy as np
import pytest

from conftest import corner_radiance, luminance

import radiosity_baker
from radiosity_baker.operators import demo


def _reopen(path):
    """Save the current file to ``path`` and open it again, as a user reopening a baked file."""
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    radiosity_baker.operators.api.forget_caches()
    bpy.ops.wm.open_mainfile(filepath=str(path))


def _radiance(names, attribute="Radiosity"):
    return {n: corner_radiance(bpy.data.objects[n], attribute) for n in names}


# --------------------------------------------------------------------------------------------
# 1. Re-baking a baked file
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("hookup", [True, False])
def test_a_baked_cornell_box_baked_again_gives_the_same_light(fresh_blend, tmp_path, hookup):
    """The demo's Cornell box baked with the display hookup (as `tools/run-demo --render`
    leaves it), saved, reopened and baked again: every surface's light as the first bake's
    (within 0.5 %), not the hookup's emission read as the material (the whole box white)."""
    objects = demo.cornell_scene(resolution=4)
    names = [o.name for o in objects]
    radiosity_baker.bake(material_hookup=hookup)
    first = _radiance(names)
    _reopen(tmp_path / "baked.blend")
    report = radiosity_baker.bake(material_hookup=hookup)
    assert not any("driven by nodes" in w for w in report.warnings), report.warnings
    for n in names:
        a, b = luminance(first[n]), luminance(_radiance([n])[n])
        assert abs(b.mean() / a.mean() - 1) < 0.005, (n, b.mean(), a.mean())
        assert np.abs(b - a).max() <= 0.005 * a.max() + 1e-9, n


@pytest.mark.parametrize("hookup", [True, False])
def test_a_lightmap_baked_room_baked_again_gives_the_same_lightmaps(fresh_blend, tmp_path,
                                                                    hookup):
    """The lightmap demo room, baked to lightmaps with or without their display materials,
    saved, reopened and baked again: the same lightmaps (within 0.5 %), not all-1.0 images
    from the display copies read as emitters."""
    import lightmap_oracle
    demo.lightmap_room_scene()
    options = dict(output="LIGHTMAP", lightmap_shared=True, lightmap_density=8.0,
                   material_hookup=hookup)
    first = lightmap_oracle.read_image(radiosity_baker.bake(**options).lightmaps[0]).copy()
    _reopen(tmp_path / "baked.blend")
    report = radiosity_baker.bake(**options)
    again = lightmap_oracle.read_image(report.lightmaps[0])
    assert again.shape == first.shape
    lit = luminance(first) > 0
    ratio = luminance(again)[lit].mean() / luminance(first)[lit].mean()
    assert abs(ratio - 1) < 0.005, ratio
    assert np.abs(luminance(again) - luminance(first)).max() <= 0.005 * luminance(first).max()
