"""What lines a real street besides buildings, and what differs between two drives down it.

Along the kerb-side slots of the town (World.parking, one every 6 m each side):
- for every pass: hedges and low fences at the back of the sidewalk (the same town, the
  season's colour); bushes in front gardens;
- drawn again each pass (`draw`): traffic in the lanes, cyclists at the kerb,
  pedestrians on the sidewalk, and temporary objects (cones, bins, construction fences).
Traffic is frozen within a pass (one mesh a pass); it differs between passes, so a
revisit sees other cars, people and clutter, and they occlude what is behind them. No
car or cyclist stands where the rig drives (World.route_xy). In winter (a condition with
`snow`), ploughed snow banks line the kerbs between the parked cars.
"""

from __future__ import annotations

import numpy as np

from lcpr_jax.data.synthetic import meshes as m

HEDGE_COLOURS = {
    "summer": (0.18, 0.36, 0.12),
    "autumn": (0.3, 0.33, 0.12),
    "winter": (0.2, 0.26, 0.14),
}
CLOTHES = np.array([[0.1, 0.1, 0.12], [0.5, 0.1, 0.1], [0.2, 0.3, 0.6], [0.8, 0.8, 0.75]])
TRAFFIC_COLOURS = np.array(
    [[0.8, 0.1, 0.1], [0.9, 0.9, 0.92], [0.08, 0.08, 0.09], [0.5, 0.52, 0.55]]
)
SNOW_COLOUR = (0.9, 0.91, 0.94)
KEEP_CLEAR = 2.6  # metres between a traffic car's centre and the rig's path


def _clear_of_route(world, points) -> np.ndarray:
    """True [n] for points [n, 2] over KEEP_CLEAR metres from every frame of the route."""
    if getattr(world, "route_xy", None) is None or not len(points):
        return np.ones(len(points), bool)
    from scipy.spatial import cKDTree

    return cKDTree(world.route_xy).query(points, workers=1)[0] > KEEP_CLEAR


def add(b, seed: int, slots: np.ndarray, condition, draw: int, world) -> None:
    """Adds street life along `slots` [P, 6] (see World.parking) of `world` to `b`."""
    from lcpr_jax.data.synthetic.scene import _add_car  # the one car model

    street = world.street
    # Organic towns' slots carry their street's width scale (a 7th column).
    widths = slots[:, 6] if slots.shape[1] > 6 else np.ones(len(slots))
    sidewalk_backs = (street.sidewalk - street.parking) * widths  # outward from a slot
    kerbs = (street.kerb - street.parking) * widths
    static = np.random.default_rng([seed, 410]).random((len(slots), 4))
    passing = np.random.default_rng([seed, 411, draw]).random((len(slots), 6))
    hedge = HEDGE_COLOURS[condition.season]
    # Where traffic and cyclists would stand (checked against the route in one query).
    lanes = np.array(street.lane_centres())
    lane_d = lanes[np.minimum((passing[:, 1] * len(lanes)).astype(int), len(lanes) - 1)]
    kerb_side = street.parking - street.edge_line() + 0.5  # cyclists
    inward = np.where(passing[:, 0] < 0.07, street.parking - lane_d, kerb_side) * widths
    spots = slots[:, :2] - slots[:, 3:5] * inward[:, None]
    clear = _clear_of_route(world, spots)
    snow = getattr(condition, "snow", 0.0)
    for i, (x, y, yaw, ox, oy, _) in enumerate(slots[:, :6]):
        sidewalk_back, kerb = sidewalk_backs[i], kerbs[i]
        out = np.array([ox, oy])
        along = np.array([np.cos(yaw), np.sin(yaw)])
        p = np.array([x, y])
        r, q = static[i], passing[i]
        # Hedges (0.8-1.8 m) or a low fence along the back of the sidewalk, in runs.
        if r[0] < 0.45:
            centre = p + out * sidewalk_back
            height = 0.8 + 1.0 * r[1]
            colour = np.clip(np.array(hedge) * (0.8 + 0.4 * r[2]), 0, 1)
            m.add_box(b, centre, (6.0, 0.7), 0.0, height, yaw, m.FOLIAGE, colour)
        elif r[0] < 0.6:
            m.add_box(
                b, p + out * sidewalk_back, (6.0, 0.08), 0.0, 1.1, yaw, m.WALL, (0.4, 0.4, 0.38)
            )
        if r[3] < 0.25:  # a bush behind the hedge line
            m.add_blob(
                b,
                (*(p + out * (sidewalk_back + 1.5) + along * 2.0 * (r[1] - 0.5)), 0.7),
                (0.9, 0.9, 0.8),
                np.random.default_rng([seed, 412, i]),
                m.FOLIAGE,
                hedge,
                keep=max(condition.foliage, 0.5),
                lumpiness=0.4,
            )
        # Traffic in a lane (either direction), frozen for this pass.
        if q[0] < 0.07 and clear[i]:
            lane = spots[i]
            heading = yaw + (np.pi if q[2] < 0.5 else 0.0)
            colour = TRAFFIC_COLOURS[int(q[3] * 4) % 4]
            _add_car(b, lane[0], lane[1], heading, colour, q[4])
        elif 0.07 <= q[0] < 0.09 and clear[i]:  # a cyclist by the road's edge
            c = spots[i]
            m.add_box(b, c, (1.7, 0.5), 0.3, 1.0, yaw, m.CAR, (0.2, 0.2, 0.22))
            m.add_box(b, c, (0.5, 0.45), 1.0, 1.75, yaw, m.WALL, CLOTHES[int(q[3] * 4) % 4])
        # Pedestrians on the sidewalk.
        if q[5] < 0.12:
            walk = kerb + 0.3 + (sidewalk_back - kerb - 0.6) * q[1]
            c = p + out * walk + along * 4.0 * (q[2] - 0.5)
            m.add_box(
                b,
                c,
                (0.45, 0.35),
                0.0,
                1.6 + 0.25 * q[4],
                yaw + q[3] * 3.0,
                m.WALL,
                CLOTHES[int(q[4] * 4) % 4],
            )
        # Temporary things: a cone, a bin, or a construction fence, there on some passes.
        if 0.12 <= q[5] < 0.16:
            c = p + out * (kerb + 0.4)
            m.add_cylinder(b, c[0], c[1], 0.18, 0.0, 0.75, m.POLE, (0.95, 0.4, 0.05), sides=6)
        elif 0.16 <= q[5] < 0.2:
            c = p + out * (kerb + 0.6) + along * 2.0
            m.add_box(b, c, (0.6, 0.6), 0.0, 1.1, yaw, m.WALL, (0.15, 0.3, 0.2))
        elif 0.2 <= q[5] < 0.215:
            c = p + out * (kerb + 0.2)
            m.add_box(b, c, (5.0, 0.1), 0.0, 1.2, yaw, m.POLE, (0.9, 0.85, 0.8))
        # Snow banks: ploughed heaps along the kerb, 0.3-0.9 m high, in most slots.
        if snow and r[2] < 0.75 * snow:
            c = p + out * (kerb - 0.35) + along * 2.0 * (r[3] - 0.5)
            height = (0.3 + 0.6 * r[1]) * snow
            m.add_blob(
                b,
                (*c, 0.0),
                (2.2 + r[3], 0.55, height),
                np.random.default_rng([seed, 413, i]),
                m.WALL,
                SNOW_COLOUR,
                lumpiness=0.3,
            )
