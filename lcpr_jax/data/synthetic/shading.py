"""Surface textures and lighting of camera pixels: facades with windows, roads with
markings, foliage, sky, Lambert sun light with shadows, haze."""

from __future__ import annotations

import numpy as np

from lcpr_jax.data.synthetic import meshes as m


def _f32(values) -> np.ndarray:
    # Shading runs in float32: half the memory traffic of float64 over 100k+ pixels.
    return np.asarray(values, np.float32)


GRASS = {"summer": (0.3, 0.44, 0.17), "autumn": (0.44, 0.4, 0.2), "winter": (0.86, 0.88, 0.92)}
SNOW = _f32([0.9, 0.91, 0.94])
ASPHALT = _f32([0.27, 0.27, 0.29])
SIDEWALK = _f32([0.56, 0.54, 0.5])
EARTH = _f32([0.38, 0.33, 0.26])
HAZE_DISTANCE = 350.0  # metres for 63 % haze


def hash_noise(*coords) -> np.ndarray:
    """Deterministic value in [0, 1) per integer lattice cell (any number of int arrays)."""
    h = np.zeros(np.shape(coords[0]), np.int64)
    for k, c in zip((73856093, 19349663, 83492791), coords, strict=False):
        h ^= (np.asarray(c, np.int64) * k) & 0xFFFFFFFF
    h = ((h ^ (h >> 15)) * 0x2C1B3C6D) & 0xFFFFFFFF
    h = ((h ^ (h >> 12)) * 0x297A2D39) & 0xFFFFFFFF
    h ^= h >> 15
    return (h & 0xFFFFFF).astype(np.float32) / np.float32(0x1000000)


def cell_noise(points, scale) -> np.ndarray:
    """hash_noise of the cells of size 1/scale that `points` [n, 3] fall in -> [n]."""
    q = np.floor(points * _f32(scale)).astype(np.int64)
    return hash_noise(q[:, 0], q[:, 1], q[:, 2])


def sun_direction(condition) -> np.ndarray:
    az, el = np.deg2rad(condition.sun_azimuth_deg), np.deg2rad(condition.sun_elevation_deg)
    return _f32([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def sky(directions, condition) -> np.ndarray:
    """Sky colour [n, 3] for unit view directions [n, 3]: horizon-to-zenith plus a sun glow."""
    up = np.clip(directions[:, 2], 0.0, 1.0) ** 0.6
    zen, hor = _f32(condition.sky_zenith), _f32(condition.sky_horizon)
    colour = hor + (zen - hor) * up[:, None]
    sun = sun_direction(condition)
    glow = (
        np.clip(
            directions[:, 0] * sun[0] + directions[:, 1] * sun[1] + directions[:, 2] * sun[2],
            0.0,
            1.0,
        )
        ** 48
    )
    return colour + 0.6 * condition.sun_strength * glow[:, None] * _f32(condition.sun_colour)


def road_markings(world, xy, query=None) -> np.ndarray:
    """True [n] where ground points lie on painted lines (also brighter for the LiDAR);
    `query` reuses `world.roads.query(xy)` when the caller has it."""
    if world.kind != "urban":
        return np.zeros(len(xy), bool)
    d, along = world.roads.query(xy) if query is None else query
    street = world.street
    dashed = np.mod(along, 9.0) < 3.5
    paint = (d < 0.12) | (np.abs(d - street.edge_line()) < 0.1)
    for line in street.lane_lines():
        paint |= (np.abs(d - line) < 0.08) & dashed
    return paint


def ground_colour(world, points, season) -> np.ndarray:
    xy = points[:, :2]
    d, along = world.roads.query(xy)
    grain = 0.88 + 0.24 * cell_noise(points, (1.7, 1.7, 1.0))[:, None]
    grass_colour = _f32(GRASS[season])
    if world.kind == "waterway":
        grass = grass_colour * (0.8 + 0.4 * cell_noise(points, (0.9, 0.9, 1.0))[:, None])
        edge = d - world.canal_half_width(along)
        slope = np.clip((edge - 0.5) / 1.5, 0.0, 1.0)[:, None]
        return EARTH * grain * (1 - slope) + grass * slope
    # Road, curb, sidewalk and verge by distance to the street centre; each part is
    # computed only for its own pixels.
    colour = np.empty((len(d), 3), np.float32)
    kerb, back = world.street.kerb, world.street.sidewalk
    road = np.flatnonzero(d < kerb)
    c = ASPHALT * grain[road]
    if season == "winter":
        c = c + (SNOW - c) * np.clip((d[road, None] - (kerb - 2.5)) / 2.5, 0, 1) * 0.7
    c[road_markings(world, xy[road], (d[road], along[road]))] = (0.85, 0.84, 0.78)
    colour[road] = c
    walk = np.flatnonzero((d >= kerb) & (d < back))
    tiles = (np.mod(along[walk], 1.5) < 0.06) | (np.mod(d[walk], 1.5) < 0.06)
    c = SIDEWALK * np.where(tiles, np.float32(0.8), np.float32(1.0))[:, None]
    if season == "winter":
        c = c * 0.5 + SNOW * 0.5
    c[d[walk] < kerb + 0.25] = (0.66, 0.66, 0.64)  # curb
    colour[walk] = c
    verge = np.flatnonzero(d >= back)
    noise = cell_noise(points[verge], (0.9, 0.9, 1.0))[:, None]
    colour[verge] = grass_colour * (0.8 + 0.4 * noise)
    return colour


def facade_windows(points, normals, params) -> np.ndarray:
    """True [n] where facade hits fall on a window pane (the camera's and the LiDAR's)."""
    u = points[:, 0] * -normals[:, 1] + points[:, 1] * normals[:, 0]
    z = points[:, 2]
    spacing, floor_h, style = params[:, 0], params[:, 1], params[:, 2]
    fu = np.mod(u / spacing, 1.0)
    fz = np.mod(z / floor_h, 1.0)
    ground_floor = z < floor_h
    window = np.where(
        ground_floor,
        (fu > 0.1) & (fu < 0.9) & (fz > 0.12) & (fz < 0.8),
        (fu > 0.25) & (fu < 0.72) & (fz > 0.32) & (fz < 0.78),
    )
    window = np.where(style == 1, (fz > 0.35) & (fz < 0.72) & (z > 0.4), window)
    return window & (style != 2)


FRAME = 0.09  # metres: window frames, mullions and transoms
FRAME_COLOUR = _f32([0.82, 0.81, 0.78])


def _window_frames(u, z, spacing, floor_h, style) -> np.ndarray:
    """True [n] on the frame bars of the panes (their border, a mullion, a transom) and on
    the sill under each upper-floor window."""
    fu, fz = np.mod(u / spacing, 1.0), np.mod(z / floor_h, 1.0)
    upper = z >= floor_h
    lo_u, hi_u = np.where(upper, 0.25, 0.1), np.where(upper, 0.72, 0.9)
    lo_z, hi_z = np.where(upper, 0.32, 0.12), np.where(upper, 0.78, 0.8)
    lo_z = np.where(style == 1, 0.35, lo_z)
    hi_z = np.where(style == 1, 0.72, hi_z)
    du = np.minimum(fu - lo_u, hi_u - fu) * spacing
    dz = np.minimum(fz - lo_z, hi_z - fz) * floor_h
    mullion = np.abs(fu - 0.5 * (lo_u + hi_u)) * spacing < 0.5 * FRAME
    transom = np.abs(fz - (lo_z + 0.7 * (hi_z - lo_z))) * floor_h < 0.5 * FRAME
    inside = (du > -0.5 * FRAME) & (dz > -0.5 * FRAME)
    frame = inside & ((du < FRAME) | (dz < FRAME) | mullion | transom)
    sill = upper & (du > -0.15) & (dz < 0) & (dz > -0.16) & (fz < lo_z)
    return (frame | sill) & (style != 2)


def facade_colour(points, normals, base, params) -> np.ndarray:
    """Window rows on building faces, framed; params: window spacing, floor height, style."""
    u = points[:, 0] * -normals[:, 1] + points[:, 1] * normals[:, 0]
    z = points[:, 2]
    spacing, floor_h, style = params[:, 0], params[:, 1], params[:, 2]
    window = facade_windows(points, normals, params)
    siding = np.where(style == 2, np.where(np.mod(u, 0.6) < 0.3, 0.92, 1.04), 1.0)
    # Storey bands (a cornice line at each floor) and plaster grain.
    band = np.mod(z, floor_h) < 0.18
    grain = 0.9 + 0.2 * cell_noise(points, (3.0, 3.0, 3.0))
    shade = siding * grain * np.where(band & (style != 2), np.float32(0.78), np.float32(1.0))
    colour = base * shade[:, None]
    # Glass: dark, varied per pane (curtains, reflections), slightly blue.
    pane = hash_noise(
        np.floor(u / spacing).astype(np.int64), np.floor(z / floor_h).astype(np.int64)
    )
    glass = _f32([0.1, 0.12, 0.16]) + 0.18 * pane[:, None]
    colour = np.where(window[:, None], glass, colour)
    frames = _window_frames(u, z, spacing, floor_h, style)
    return np.where(frames[:, None], FRAME_COLOUR, colour)


def surface_colour(world, condition, points, normals, material, base, params) -> np.ndarray:
    """Albedo [n, 3] of hit surfaces before lighting."""
    # Group the hits by material once (contiguous slices) instead of masking per material.
    order = np.argsort(material, kind="stable")
    bounds = np.searchsorted(material[order], np.arange(m.NUM_MATERIALS + 1))
    colour = np.empty((len(material), 3), np.float32)
    season = condition.season
    for mat in range(m.NUM_MATERIALS):
        sel = order[bounds[mat] : bounds[mat + 1]]
        if not len(sel):
            continue
        c = base[sel]
        if mat == m.GROUND:
            c = ground_colour(world, points[sel], season)
        elif mat == m.FACADE:
            c = facade_colour(points[sel], normals[sel], c, params[sel])
        elif mat == m.ROOF and season == "winter":
            c = np.broadcast_to(SNOW, c.shape)
        elif mat == m.FOLIAGE:
            c = c * (0.7 + 0.6 * cell_noise(points[sel], (2.5, 2.5, 2.5)))[:, None]
        elif mat in (m.TRUNK, m.WALL):
            c = c * (0.85 + 0.3 * cell_noise(points[sel], (5.0, 5.0, 1.5)))[:, None]
        elif mat == m.CAR:
            c = np.where((points[sel, 2] < 0.45)[:, None], np.float32(0.08), c)  # wheels, sill
        colour[sel] = c
    return colour


def light(condition, normals, lit) -> np.ndarray:
    """Irradiance [n, 3]: ambient sky light plus the sun where `lit` [n] (not shadowed)."""
    sun = sun_direction(condition)
    lambert = (
        np.clip(normals[:, 0] * sun[0] + normals[:, 1] * sun[1] + normals[:, 2] * sun[2], 0.0, None)
        * lit
    )
    # Faces toward the sky get more ambient light than walls (a cheap sky-occlusion term).
    ambient = condition.ambient * (0.75 + 0.25 * np.clip(normals[:, 2], 0.0, 1.0))
    sun = condition.sun_strength * _f32(condition.sun_colour) * (1.0 - 0.3 * condition.ambient)
    return ambient[:, None] + lambert[:, None] * sun


LAMP_COLOUR = _f32([1.0, 0.78, 0.5])  # sodium-like street lights
HEADLIGHT_COLOUR = _f32([1.0, 0.97, 0.92])
LAMP_POWER, HEADLIGHT_POWER = 6.0, 40.0  # irradiance x metres^2 at full `lights`


def artificial_light(world, condition, points, normals, eye=None, forward=None) -> np.ndarray:
    """Irradiance [n, 3] of the street lamps (the two nearest each point, no shadows) and
    of the headlights (a cone along `forward` from `eye`), scaled by `condition.lights`."""
    lights = getattr(condition, "lights", 0.0)
    out = np.zeros((len(points), 3), np.float32)
    if not lights or not len(points):
        return out
    lamps = getattr(world, "lamps", None)
    if lamps is not None and len(lamps) >= 2:
        from scipy.spatial import cKDTree

        dist, idx = cKDTree(lamps).query(points, k=2, distance_upper_bound=40.0, workers=1)
        for k in range(2):
            ok = np.flatnonzero(np.isfinite(dist[:, k]))
            to_lamp = lamps[idx[ok, k]] - points[ok]
            d = np.maximum(dist[ok, k], 1.0).astype(np.float32)
            cos = np.clip(dot_rows(normals[ok], to_lamp) / d, 0.0, None)
            out[ok] += (LAMP_POWER * lights * cos / d**2)[:, None] * LAMP_COLOUR
    if eye is not None:
        v = points - _f32(eye)
        d = np.maximum(np.linalg.norm(v, axis=1), 1.0)
        along = dot_rows(v, np.broadcast_to(_f32(forward), v.shape)) / d
        beam = np.exp((along - 1.0) / 0.02) * (along > 0)  # ~11 degrees half width
        cos = np.clip(-dot_rows(normals, v) / d, 0.0, None)
        out += (HEADLIGHT_POWER * lights * beam * cos / d**2)[:, None] * HEADLIGHT_COLOUR
    return out


def dot_rows(a, b) -> np.ndarray:
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def haze(colour, distance, condition) -> np.ndarray:
    f = (1.0 - np.exp(-distance / getattr(condition, "visibility", HAZE_DISTANCE)))[:, None]
    return colour * (1 - f) + _f32(condition.sky_horizon) * f
