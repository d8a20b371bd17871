"""A sphere light partly hidden behind an edge: the part that shows lies to one side of its
centre, and each visible sample counts with its own cosine at the receiver (the centre's put a
wall beside a lamp shade's rim 3–6 % under Cycles in its penumbra)."""
import numpy as np

from radiosity_baker.core.lights import direct_irradiance
from radiosity_baker.core.raycast import RayCaster
from radiosity_baker.core.scene import POINT, Lights

CENTRE = np.array([0.0, 0.5, 1.62])
RADIUS = 0.05
EDGE_Z, EDGE_X = 1.70, (0.05, 0.35)      # a horizontal strip just above the bulb


def _exact_share(point, normal, n=400_000):
    """Cosine-weighted share of the sphere's cone of directions that passes the strip
    (uniform over the cone's solid angle: the sphere's radiance is even)."""
    rng = np.random.default_rng(7)
    v = CENTRE - point
    d = np.linalg.norm(v)
    w = v / d
    a = np.cross(w, [0.0, 0.0, 1.0])
    a /= np.linalg.norm(a)
    b = np.cross(w, a)
    cos_a = np.sqrt(1.0 - (RADIUS / d) ** 2)
    ct = 1.0 - rng.random(n) * (1.0 - cos_a)
    st = np.sqrt(1.0 - ct ** 2)
    ph = 2.0 * np.pi * rng.random(n)
    dirs = ct[:, None] * w + st[:, None] * (np.cos(ph)[:, None] * a + np.sin(ph)[:, None] * b)
    t = (EDGE_Z - point[2]) / dirs[:, 2]
    x = point[0] + t * dirs[:, 0]
    hidden = (t > 0) & (t < d) & (x >= EDGE_X[0]) & (x <= EDGE_X[1])
    cos = np.maximum(dirs @ normal, 0.0)
    return float((cos * ~hidden).sum() / cos.sum())


def test_a_bulb_half_hidden_by_an_edge_counts_each_visible_samples_cosine():
    q = np.array([(EDGE_X[0], -1, EDGE_Z), (EDGE_X[0], 2, EDGE_Z), (EDGE_X[1], 2, EDGE_Z),
                  (EDGE_X[1], -1, EDGE_Z)])
    caster = RayCaster(np.array([[q[0], q[1], q[2]], [q[0], q[2], q[3]]]))
    lights = Lights.concat([dict(names="Bulb", kind=POINT, position=tuple(CENTRE),
                                 direction=(0, 0, -1), axis_u=(1, 0, 0), axis_v=(0, 1, 0),
                                 power=(40.0,) * 3, radius=RADIUS, soft_falloff=1.0)])
    # Points on a wall 0.6 m away, facing the bulb: in the edge's penumbra, and one in full view.
    points = np.array([[0.6, 0.5, 2.4], [0.6, 0.5, 2.2], [0.6, 0.5, 1.5]])
    normals = np.tile([-1.0, 0.0, 0.0], (len(points), 1))
    d2 = ((points - CENTRE) ** 2).sum(axis=1)
    unoccluded = 40.0 / (4 * np.pi) * (0.6 / np.sqrt(d2)) / (d2 + RADIUS ** 2)
    shares = np.mean([direct_irradiance(lights, points, normals, caster, 1e-5, 16,
                                        np.random.default_rng(seed), far=100.0)[:, 0]
                      for seed in range(20)], axis=0) / unoccluded
    exact = np.array([_exact_share(p, n) for p, n in zip(points, normals)])
    print("shares", np.round(shares, 4), "exact", np.round(exact, 4))
    assert 0.15 < exact[1] < exact[0] < 0.5 and exact[2] == 1.0
    # The centre's cosine made these 2.7 % and 6.0 % low.
    assert np.all(np.abs(shares[:2] / exact[:2] - 1.0) < 0.025), (shares, exact)
    assert abs(shares[2] - 1.0) < 1e-9
