"""A lamp shade's inside, lit by its bulb at point-blank range, sends the light its elements
hold — not the interpolation of their corners', which misses the bulge of the bulb's light
between two rings of corners (ray gathering shoots such bright surfaces with analytic rows)."""
import numpy as np
import pytest

from conftest import baked_office_core
from radiosity_baker.core import solver as solver_mod
from radiosity_baker.core.hierarchy import bilinear_weights
from radiosity_baker.core.lights import direct_irradiance, light_irradiance


LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


def _sent(scene, r, elements, n, light_samples):
    """(exact, corners): the luminance power the lamp's direct light leaves the quads
    ``elements`` with — its mean over n × n points of each (``light_samples`` shadow rays) —
    and what the bilinear interpolation of their corners' light (the bake's) makes of it."""
    h, rows = r.hierarchy, r.cache.rows
    ev = h.element_vertices[elements]
    s = (np.arange(n) + 0.5) / n
    wts = bilinear_weights(*[x.ravel() for x in np.meshgrid(s, s)])            # (n², 4)
    pts = np.einsum("pc,kcj->kpj", wts, h.receiver_position[ev]).reshape(-1, 3)
    normals = np.repeat(h.receiver_normal[ev[:, 0]], len(wts), axis=0)
    unit = direct_irradiance(scene.lights, pts, normals, rows.caster,
                             1e-5 * h.diagonal, light_samples, np.random.default_rng(0),
                             far=10 * h.diagonal, per_light=True)
    exact = light_irradiance(unit, scene.lights).reshape(len(elements), len(wts), 3).mean(axis=1)
    E_corner = light_irradiance(r.cache.unit_direct[ev.ravel()], scene.lights).reshape(
        len(elements), 4, 3).mean(axis=1)
    rho = h.receiver_rho[ev[:, 0]]
    area = h.element_area[elements]
    return (float(area @ ((rho * exact / np.pi) @ LUMINANCE)),
            float(area @ ((rho * E_corner / np.pi) @ LUMINANCE)))


@pytest.fixture(scope="module")
def office():
    scene, r = baked_office_core(4)
    yield scene, r
    r.cache.close()


def test_the_shade_sends_the_mean_of_its_bulbs_light(office):
    scene, r = office
    h, rows = r.hierarchy, r.cache.rows
    saved = rows.saved["ray_gather"]
    bright = np.flatnonzero(np.isin(h.element_patch, saved["secondary"]))
    delta = solver_mod._bright_bubble(h, bright, saved["bright_bubble"], scene.lights)
    assert delta is not None
    # The shade's inside: quads facing its axis (the bulb).
    ev = h.element_vertices[bright]
    poly = h.receiver_position[ev]
    to_bulb = scene.lights.position[0] - poly.mean(axis=1)
    facing = np.einsum("ij,ij->i", h.receiver_normal[ev[:, 0]], to_bulb) > 0
    quad = (h.element_nverts[bright] == 4) & facing
    assert quad.sum() >= 50
    e, delta = bright[quad], delta[quad]
    # The exact mean of the bulb's light over each element: 8 × 8 points, 64 light samples.
    sent_exact, sent_corners = _sent(scene, r, e, 8, 64)
    sent = sent_corners + float(h.element_area[e] @ (delta @ LUMINANCE))
    print(f"corners {sent_corners / sent_exact:.4f}, with bubbles {sent / sent_exact:.4f}")
    # The corners alone fall short by more than a percent; with the bubbles, within 0.3 %.
    assert sent_corners < 0.99 * sent_exact, sent_corners / sent_exact
    assert abs(sent / sent_exact - 1) < 3e-3, sent / sent_exact


def test_the_table_takes_the_lamps_light_inside_its_elements(office):
    """The bulb's light pools on the ceiling above its shade and on the floor under it, and the
    corners' interpolation misses its bulge inside every element there (the lamp's first bounce
    was 1 % short over those elements). The gather table's rays that land in them take their
    bubbles, the Blender lights' as the emitters': with them the elements send their exact mean
    within 0.3 %."""
    scene, r = office
    h, rows = r.hierarchy, r.cache.rows
    saved = rows.saved["ray_gather"]
    bubble = saved["light_bubble"]
    assert bubble is not None
    beta = solver_mod._light_bubble(h, bubble, scene.lights)
    # The table's elements (the bright surfaces' rows send their own bubbles), quads.
    bright = np.isin(h.element_patch, saved["secondary"])
    e = bubble[0][~bright[bubble[0]] & (h.element_nverts[bubble[0]] == 4)]
    assert len(e) >= 500
    sent_exact, sent_corners = _sent(scene, r, e, 6, 16)
    # A quad's bubble 2s(1 − s) + 2t(1 − t) averages 2/3 of its centre's value.
    sent = sent_corners + float(h.element_area[e] @ ((2.0 / 3.0 * beta[e]) @ LUMINANCE))
    print(f"corners {sent_corners / sent_exact:.4f}, with bubbles {sent / sent_exact:.4f}")
    assert sent_corners < 0.995 * sent_exact, sent_corners / sent_exact
    assert abs(sent / sent_exact - 1) < 3e-3, sent / sent_exact
