"""Direct light from Blender lights at every receiver, with shadow rays, in Cycles' units.

Conventions (Cycles 5.x source, checked against Cycles bakes in ``tests/``):

- point / spot of power P (W): intensity ``I = P / (4π)`` W/sr, ``E = I cosθ / d²``; a point with a
  radius is a sphere of the same total power, which outside it gives the same irradiance, or with
  "soft falloff" (Blender's default) a disc facing the receiver, ``E = I cosθ / (d² + r²)``; soft
  shadows come from sampling that disc;
- spot attenuation: ``smoothstep((cosφ − cos(size/2)) / (blend · (1 − cos(size/2))))``;
- sun of strength S (W/m²): ``E = S cosθ``; an angle gives soft shadows;
- area light of power P and area A: radiance ``L = P / (π A)`` from its −Z side only; the
  irradiance is the analytic polygon form factor ``E = π L F`` times the visible fraction;
- world (a uniform Background of colour × strength = radiance L at infinity): ``E = π L`` times
  the cosine-weighted share of directions that escape the scene. Through a *portal* (an area
  light marked as one, as in Cycles) that share is the portal's analytic form factor times the
  fraction of shadow rays through it that escape; the directions outside every portal are
  sampled with cosine-weighted rays (so an unmarked opening and the outside still get the sky).
"""
import numpy as np

from .formfactor import point_polygon_form_factor, stratified_unit_square
from .scene import AREA, DISK, ELLIPSE, POINT, SPOT, SUN, WORLD

_DISK_SIDES = 32
#: Receivers per batch of world rays (points × world samples × 3 floats stay small).
_WORLD_CHUNK = 8192


def _orthonormal(d):
    """Two unit vectors orthogonal to each unit vector in d (k, 3)."""
    a = np.where(np.abs(d[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    u = np.cross(d, a)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return u, np.cross(d, u)


def _disk_samples(uv):
    """Concentric-free polar map of unit-square samples onto the unit disk → (s, 2)."""
    r = np.sqrt(uv[:, 0])
    t = 2 * np.pi * uv[:, 1]
    return np.stack([r * np.cos(t), r * np.sin(t)], axis=1)


def spot_attenuation(cos_angle, spot_size, spot_blend):
    """Cycles' spot mask: smoothstep on the cosine, hard edge when blend is 0."""
    cos_half = np.cos(spot_size / 2)
    denom = spot_blend * (1 - cos_half)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(denom > 0, (cos_angle - cos_half) / np.where(denom > 0, denom, 1.0),
                     np.where(cos_angle > cos_half, 1.0, 0.0))
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3 - 2 * t)


def area_light_polygon(lights, i):
    """World polygon of area light i: (m, 3), counter-clockwise seen from its lit (−Z) side."""
    c = lights.position[i]
    au = lights.axis_u[i] * lights.size_u[i] * 0.5
    av = lights.axis_v[i] * lights.size_v[i] * 0.5
    if lights.shape[i] in (DISK, ELLIPSE):
        # Area-preserving inscribed polygon: scale the radius so the polygon's area is πab.
        k = np.sqrt(2 * np.pi / (_DISK_SIDES * np.sin(2 * np.pi / _DISK_SIDES)))
        t = -2 * np.pi * np.arange(_DISK_SIDES) / _DISK_SIDES
        return c + k * (np.cos(t)[:, None] * au + np.sin(t)[:, None] * av)
    return c + np.array([-au - av, -au + av, au + av, au - av])


def area_light_area(lights, i):
    a = lights.size_u[i] * lights.size_v[i] * np.linalg.norm(lights.axis_u[i]) * \
        np.linalg.norm(lights.axis_v[i])
    return a * (np.pi / 4 if lights.shape[i] in (DISK, ELLIPSE) else 1.0)


def _rotated(uv, idx, rotation):
    """(len(idx), s, 2) light-sample points: the shared stratified pattern ``uv`` (s, 2), shifted
    per point by ``rotation`` (r, 2) modulo 1 (Cranley–Patterson), or the same for all."""
    if rotation is None:
        return np.broadcast_to(uv, (len(idx),) + uv.shape)
    return (uv[None] + rotation[idx][:, None, :]) % 1.0


#: A point whose light samples disagree (it lies in a penumbra) is measured again with this many
#: times the light samples. Why: the samples form one stratified pattern, and across a penumbra
#: the share of it that a point sees moves in steps of 1/samples — an error of up to a sixteenth
#: of the light at the default 16, the same sign over a whole stretch of the penumbra (a lamp
#: shade's rim on the wall: up to 40 % there against Cycles). Only penumbra points pay for it.
#: At 8× (128 samples) the office's direct light was 0.63 % off Cycles' (``bounces=0``), most
#: of it on the walls in the shade rim's penumbra, and half of that our own seed noise; at 32×
#: (512) 0.28 %, for 1.8 M more rays (13 %) at 64 visibility samples.
_PENUMBRA_MORE = 32
#: …but with at most this many samples (lightmap texels already cast many).
_PENUMBRA_MAX = 512


def _visible_share(caster, origin, idx, targets, samples, rng, rotation, rim=None, weight=None,
                   more=_PENUMBRA_MORE):
    """(len(idx),) share of a light's sample points that each point ``idx`` sees from ``origin``;
    ``targets(sub, uv)`` gives the (len(sub), s, 3) ray ends of points ``idx[sub]`` for
    unit-square samples ``uv`` (len(sub), s, 2). Points in a penumbra are measured again with a
    finer pattern of ``more × samples`` (default :data:`_PENUMBRA_MORE`; 1: not measured again).

    ``rim`` (n, 2): unit-square points on the light's outline. A point whose samples all agree
    but whose view of the outline does not is in a penumbra too: the sliver of a light that
    shows past an edge (or hides behind one) lies along its outline, where a stratified
    pattern of 16 can miss it whole (a wall above a lamp shade, lit by the top of the bulb).

    ``weight(sub, tgt)`` (len(sub), s): each sample's weight (its cosine at the point and its
    distance), for a weighted share — the part of a light that shows past an edge lies to one
    side of its centre, and its cosine there is not the centre's."""

    def share(sub, tgt, seen):
        if weight is None:
            return seen.mean(axis=1)
        wt = weight(sub, tgt)
        total = wt.sum(axis=1)
        return np.where(total > 0, (seen * wt).sum(axis=1) / np.where(total > 0, total, 1.0),
                        seen.mean(axis=1))

    uv = _rotated(stratified_unit_square(samples, rng), idx, rotation)
    tgt = targets(np.arange(len(idx)), uv)
    vis = share(np.arange(len(idx)), tgt,
                caster.visible(np.repeat(origin[idx], samples, axis=0),
                               tgt.reshape(-1, 3)).reshape(len(idx), samples))
    mixed = (vis > 0) & (vis < 1)
    if rim is not None and samples > 1:
        agree = np.flatnonzero(~mixed)
        if len(agree):
            ends = targets(agree, _rotated(rim, idx[agree], rotation))
            seen = caster.visible(np.repeat(origin[idx[agree]], len(rim), axis=0),
                                  ends.reshape(-1, 3)).reshape(len(agree), len(rim)).mean(axis=1)
            mixed[agree] = seen != vis[agree]
    part = np.flatnonzero(mixed)
    m = min(samples * more, _PENUMBRA_MAX)
    if len(part) and m > samples:
        uv = _rotated(stratified_unit_square(m, rng), idx[part], rotation)
        tgt = targets(part, uv)
        more = share(part, tgt, caster.visible(np.repeat(origin[idx[part]], m, axis=0),
                                               tgt.reshape(-1, 3)).reshape(len(part), m))
        vis[part] = more          # the coarse pattern's steps would bias the sum
    return vis


def _rim(samples, disc):
    """(samples, 2) unit-square points evenly along a light's outline: the unit circle of
    :func:`_disk_samples` (``disc``) or the square's perimeter."""
    t = (np.arange(samples) + 0.5) / samples
    if disc:
        return np.stack([np.full(samples, 1.0 - 1e-9), t], axis=1)
    corners = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.0]])
    e = np.floor(4.0 * t).astype(int)
    f = (4.0 * t - e)[:, None]
    return corners[e] + (corners[e + 1] - corners[e]) * f


def _cosine_directions(uv, normals):
    """Cosine-weighted unit directions (n, s, 3) about ``normals`` (n, 3) from ``uv`` (n, s, 2)."""
    r = np.sqrt(uv[..., 0])
    phi = 2 * np.pi * uv[..., 1]
    u, v = _orthonormal(normals)
    z = np.sqrt(np.maximum(1.0 - uv[..., 0], 0.0))
    return ((r * np.cos(phi))[..., None] * u[:, None] + (r * np.sin(phi))[..., None] * v[:, None]
            + z[..., None] * normals[:, None])


def _through_portal(lights, j, org, dirs):
    """(k,) bool: rays ``org + t·dirs`` (t > 0) that pass through portal ``j``'s opening from its
    lit (−Z) side."""
    n = lights.direction[j]
    denom = dirs @ n
    t = ((lights.position[j] - org) @ n) / np.where(np.abs(denom) > 1e-300, denom, 1e-300)
    p = org + t[:, None] * dirs - lights.position[j]
    au, av = lights.axis_u[j], lights.axis_v[j]
    a = (p @ au) / max(au @ au, 1e-300) / max(lights.size_u[j], 1e-300)
    b = (p @ av) / max(av @ av, 1e-300) / max(lights.size_v[j], 1e-300)
    if lights.shape[j] in (DISK, ELLIPSE):
        inside = a * a + b * b <= 0.25
    else:
        inside = (np.abs(a) <= 0.5) & (np.abs(b) <= 0.5)
    # From the lit side (in front of the portal) outwards: against its emission axis.
    return (t > 0) & (denom < 0) & inside


def _area_samples(lights, j, points, normals, samples, rng, rotation):
    """The points in front of area light (or portal) ``j`` that see it, their analytic form
    factors to it and ``samples`` stratified points on it each: (idx (k,), F (k,), targets
    (k, s, 3)), or None when no point sees it."""
    got = _area_facing(lights, j, points, normals)
    if got is None:
        return None
    idx, F = got
    uv = _rotated(stratified_unit_square(samples, rng), idx, rotation)
    return idx, F, _area_points(lights, j, uv)


def _area_facing(lights, j, points, normals):
    """(idx (k,), F (k,)): the points in front of area light ``j`` with a form factor to it,
    or None."""
    poly = area_light_polygon(lights, j)
    # One-sided: only points on the light's −Z side are lit.
    front = (points - lights.position[j]) @ lights.direction[j] > 0
    idx = np.flatnonzero(front)
    if len(idx) == 0:
        return None
    F = point_polygon_form_factor(points[idx], normals[idx],
                                  np.broadcast_to(poly, (len(idx),) + poly.shape))
    sel = F > 0
    idx, F = idx[sel], F[sel]
    if len(idx) == 0:
        return None
    return idx, F


def _area_points(lights, j, uv):
    """(..., 3) points on area light ``j`` at unit-square samples ``uv`` (..., 2)."""
    if lights.shape[j] in (DISK, ELLIPSE):
        st = _disk_samples(uv.reshape(-1, 2)).reshape(uv.shape) * 0.5
    else:
        st = uv - 0.5
    return (lights.position[j] + st[..., 0:1] * lights.axis_u[j] * lights.size_u[j]
            + st[..., 1:2] * lights.axis_v[j] * lights.size_v[j])


def world_irradiance(lights, points, normals, caster, offset, samples, world_samples, rng, far,
                     rotation=None, environment=None):
    """(r, 3) irradiance per unit strength of the world at oriented points.

    A uniform world (radiance 1 in every band): ``π ×`` (the portals' visible analytic form
    factors + the cosine-weighted share of ``world_samples`` rays that escape without passing
    through a portal). With an ``environment`` map each escaping ray (through a portal or not)
    carries the map's radiance along it instead of 1. A ray escapes when it hits nothing within
    ``far``.
    """
    n_pts = len(points)
    E = np.zeros((n_pts, 3))

    def seen(d, free):
        # (k, 3) radiance of escaping rays along unit directions d (k, 3).
        if environment is None:
            return np.repeat(free[:, None].astype(np.float64), 3, axis=1)
        return environment.radiance(d) * free[:, None]

    origin = points + normals * offset
    portals = np.flatnonzero((lights.kind == AREA) & (lights.portal > 0))
    for j in portals:
        got = _area_samples(lights, j, points, normals, samples, rng, rotation)
        if got is None:
            continue
        idx, F, tgt = got
        d = tgt - origin[idx][:, None, :]
        d /= np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-300)
        org = np.repeat(origin[idx], samples, axis=0)
        d = d.reshape(-1, 3)
        L = seen(d, caster.visible(org, org + far * d)).reshape(len(idx), samples, 3)
        E[idx] += np.pi * F[:, None] * L.mean(axis=1)
    if world_samples <= 0:
        return E
    base = stratified_unit_square(world_samples, rng)
    for a in range(0, n_pts, _WORLD_CHUNK):
        b = min(a + _WORLD_CHUNK, n_pts)
        uv = (base[None] + rng.random((b - a, 1, 2))) % 1.0
        d = _cosine_directions(uv, normals[a:b]).reshape(-1, 3)
        org = np.repeat(origin[a:b], world_samples, axis=0)
        free = caster.visible(org, org + far * d)      # (a share, through glass panes)
        for j in portals:
            free = free * ~_through_portal(lights, j, org, d)
        E[a:b] += np.pi * seen(d, free).reshape(b - a, world_samples, 3).mean(axis=1)
    return E


def direct_irradiance(lights, points, normals, caster, offset, samples, rng, far, rotation=None,
                      per_light=False, world_samples=64, environment=None, refine=True):
    """Irradiance from every Blender light at oriented points.

    Parameters
    ----------
    lights : Lights
    points : (r, 3) float64 — receiving points
    normals : (r, 3) float64 — unit normals of the receiving side
    caster : RayCaster
    offset : float — ray end offset in scene units
    samples : int — shadow rays per point for lights with a size
    rng : numpy Generator
    far : float — a length beyond the scene, for sun rays
    rotation : (r, 2) float64 in [0, 1) or None — a per-point shift of the stratified light
        samples. Without it every point samples a light at the same places, which is smooth
        from point to point (receivers interpolated over elements); with it neighbouring points
        sample differently, so a penumbra made of many points (lightmap texels) shows noise
        that averages out instead of contour bands.

    world_samples : int
        Cosine-weighted rays per point for the world's light outside the portals.
    environment : Environment or None
        The world's map, for WORLD lights with a ``band``.
    per_light : bool
        Return each light's irradiance per unit of its ``power`` instead (colour-free: a relight
        with new colours or strengths multiplies it by the new powers).
    refine : bool
        Measure penumbra points again with :data:`_PENUMBRA_MORE` × the samples (False: the
        first pattern only, for a caller that leaves penumbras out).

    Returns
    -------
    (r, 3) float64 irradiance (W/m²) per RGB band, or with ``per_light`` (r, l) per unit power.
    """
    unit = np.zeros((len(points), len(lights)))
    origin = points + normals * offset
    more = _PENUMBRA_MORE if refine else 1
    world = None
    for i in range(len(lights)):
        kind = lights.kind[i]
        if kind in (POINT, SPOT):
            w = lights.position[i] - points
            d2 = np.einsum("ij,ij->i", w, w)
            d = np.sqrt(d2)
            cos_r = np.einsum("ij,ij->i", w, normals) / np.maximum(d, 1e-300)
            intensity = np.ones(len(points)) / (4 * np.pi)
            if kind == SPOT:
                intensity = intensity * spot_attenuation(
                    np.einsum("ij,j->i", -w, lights.direction[i]) / np.maximum(d, 1e-300),
                    lights.spot_size[i], lights.spot_blend[i])
            r_i = lights.radius[i]
            # The light's disc (it faces the point) reaches this far above and below the point's
            # tangent plane around its centre's height h: lit while part of it is above.
            h = cos_r * d
            reach = r_i * np.sqrt(np.maximum(1.0 - cos_r * cos_r, 0.0))
            lit = (h > -reach) & (intensity > 0) & (d > r_i)
            idx = np.flatnonzero(lit)
            if len(idx) == 0:
                continue
            if r_i > 0:
                u, v = _orthonormal(w[idx] / d[idx, None])

                def disk(sub, uv, u=u, v=v, r=r_i, c=lights.position[i]):
                    xy = _disk_samples(uv.reshape(-1, 2)).reshape(uv.shape) * r
                    return c + xy[..., 0:1] * u[sub, None] + xy[..., 1:2] * v[sub, None]

                def weight(sub, tgt, idx=idx, r2=r_i ** 2):
                    # Cycles' estimate of a disc sample: cosθ_s · d / t³ (its pdf turns the
                    # disc's area into solid angle with cos = d / t), here times d² + r² so
                    # that it averages to cosθ of the centre over the whole disc.
                    ray = tgt - origin[idx[sub]][:, None, :]
                    t = np.maximum(np.linalg.norm(ray, axis=-1), 1e-300)
                    dd = d[idx[sub], None]
                    return np.maximum(np.einsum("ksj,kj->ks", ray, normals[idx[sub]]), 0.0) \
                        * dd * (dd * dd + r2) / (t * t * t * t)

                # Each visible sample weighted by its own cosine and distance (in a penumbra the
                # visible part of the bulb is off its centre: with the centre's cosine, the
                # share behind an edge 3 cm above a bulb came out 3–6 % under the exact
                # integral, whatever the samples).
                vis = _visible_share(caster, origin, idx, disk, samples, rng, rotation,
                                     _rim(samples, True), weight=weight, more=more)
                # A disc across the horizon (a lamp's pole just under its bulb): each sample's
                # own weight, the part under the horizon dark, instead of the centre's cosine.
                cross = np.flatnonzero(np.abs(h[idx]) < reach[idx])
                if len(cross):
                    m = max(samples, min(samples * more, _PENUMBRA_MAX))
                    tgt = disk(cross, _rotated(stratified_unit_square(m, rng), idx[cross], rotation))
                    wt = weight(cross, tgt)
                    seen = caster.visible(np.repeat(origin[idx[cross]], m, axis=0),
                                          tgt.reshape(-1, 3)).reshape(len(cross), m)
                    vis = vis * np.maximum(cos_r[idx], 0.0)
                    vis[cross] = (wt * seen).mean(axis=1)
                else:
                    vis = vis * cos_r[idx]
            else:
                vis = caster.visible(origin[idx], np.broadcast_to(lights.position[i],
                                                                  (len(idx), 3))) * cos_r[idx]
            falloff = d2[idx] + lights.soft_falloff[i] * r_i ** 2
            unit[idx, i] += intensity[idx] / falloff * vis
        elif kind == SUN:
            to_sun = -lights.direction[i]
            cos_r = normals @ to_sun
            idx = np.flatnonzero(cos_r > 0)
            if len(idx) == 0:
                continue
            half = lights.radius[i] / 2
            if half > 0:
                u, v = _orthonormal(to_sun[None, :])

                def cone(sub, uv, u=u, v=v, t=np.tan(half), to_sun=to_sun):
                    xy = _disk_samples(uv.reshape(-1, 2)).reshape(uv.shape) * t
                    dirs = to_sun + xy[..., 0:1] * u + xy[..., 1:2] * v
                    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
                    return origin[idx[sub]][:, None, :] + far * dirs

                vis = _visible_share(caster, origin, idx, cone, samples, rng, rotation,
                                     _rim(samples, True), more=more)
            else:
                vis = caster.visible(origin[idx], origin[idx] + far * to_sun)
            unit[idx, i] += cos_r[idx] * vis
        elif kind == WORLD:
            if world is None:     # every WORLD light (the bands of one map) shares the rays
                world = world_irradiance(lights, points, normals, caster, offset, samples,
                                         world_samples, rng, far, rotation,
                                         environment if lights.band.any() else None)
            unit[:, i] += world[:, max(int(lights.band[i]) - 1, 0)]
        elif kind == AREA:
            if lights.portal[i] > 0:
                continue      # a portal only steers the world's light
            area = area_light_area(lights, i)
            if not area > 0:
                continue
            got = _area_facing(lights, i, points, normals)
            if got is None:
                continue
            idx, F = got

            def on_light(sub, uv, j=i):
                return _area_points(lights, j, uv) + lights.direction[j] * offset

            vis = _visible_share(caster, origin, idx, on_light, samples, rng, rotation,
                                 _rim(samples, lights.shape[i] in (DISK, ELLIPSE)), more=more)
            # Radiance P / (π A) per unit power: E = π L F · visible.
            unit[idx, i] += F * vis / area
    return unit if per_light else light_irradiance(unit, lights)


def light_irradiance(unit, lights):
    """(r, 3) irradiance from the per-unit-power irradiance ``unit`` (r, l) of ``lights``."""
    E = np.zeros((len(unit), 3))
    for i in range(len(lights)):
        E += unit[:, i:i + 1] * lights.power[i][None, :]
    return E
