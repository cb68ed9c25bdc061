"""House fronts with depth: window walls recessed between piers, recessed doorways and
arcades on the ground floor, balconies, attic storeys set back (what the laser enters).

A recessed house has the footprint and window grid of the flat box it replaces; its
details come from an rng of its own, so turning recesses on moves no other house.
"""

from __future__ import annotations

import numpy as np

from lcpr_jax.data.synthetic import meshes as m

RAILING_COLOURS = np.array([[0.2, 0.2, 0.22], [0.75, 0.74, 0.7], [0.35, 0.25, 0.18]])


def add_recessed_house(b, centre, along, depth, yaw, height, colour, roof, params, front):
    """A house of footprint `along` x `depth` (metres) centred at `centre` [2], turned by
    `yaw`, `height` metres tall, its street face toward `front` [2] (a unit vector across
    the footprint); `params` (window spacing, floor height, style) as shading.facade_windows.
    """
    spacing, floor_h, style = (float(v) for v in params)
    centre, front = np.asarray(centre, np.float64), np.asarray(front, np.float64)
    direction = np.array([np.cos(yaw), np.sin(yaw)])
    key = np.floor(np.abs(centre) * 10.0).astype(np.int64).tolist()
    rng = np.random.default_rng([*key, int(height * 10), 917])
    blank = (spacing, floor_h, 2.0)  # no panes on piers and ledges

    def box(t0, t1, q0, q1, z0, z1, material=m.FACADE, col=colour, par=params, top=True):
        """t: metres along the front from the centre; q: metres behind the front line."""
        c = centre + direction * (t0 + t1) / 2 + front * (depth / 2 - (q0 + q1) / 2)
        m.add_box(
            b,
            c,
            (t1 - t0, q1 - q0),
            z0,
            z1,
            yaw,
            material,
            col,
            par,
            top_material=m.ROOF if top else None,
            top_colour=roof,
        )

    half = along / 2
    recess = rng.uniform(0.3, 0.7)  # window wall behind the piers' faces
    floors = max(int(height // floor_h), 1)
    room = depth - recess - 1.0  # deepest a doorway or an attic's setback may go
    attic = floors >= 3 and rng.random() < 0.3 and room > 2.5
    top = height - floor_h if attic else height
    # Piers between the window columns: shading puts the panes at 0.1-0.9 (ground floor)
    # and 0.25-0.72 (upper) of each spacing along u = -x n_y + y n_x (n: the face's normal).
    wall = centre + front * (depth / 2 - recess)
    u0 = -wall[0] * front[1] + wall[1] * front[0]
    sign = -direction[0] * front[1] + direction[1] * front[0]  # du / dt: +-1
    lo, hi = sorted((u0 - sign * half, u0 + sign * half))
    ks = np.arange(np.ceil(lo / spacing - 0.99), np.floor(hi / spacing - 0.99) + 1)
    cuts = np.sort(((ks + 0.99) * spacing - u0) * sign)
    width = 0.18 * spacing
    cuts = cuts[np.abs(cuts) < half - width - 0.3]
    edges = np.r_[-half, cuts, half]  # bay boundaries: pier centres (the ends at the corners)
    for k, t in enumerate(edges):
        t0, t1 = max(t - width / 2, -half), min(t + width / 2, half)
        if k == 0 or k == len(edges) - 1:  # corner piers, 0.45 m wide
            t0, t1 = (-half, 0.45 - half) if k == 0 else (half - 0.45, half)
        box(t0, t1, 0.0, recess + 0.05, 0.0, top, par=blank)
    ground = floor_h if height > floor_h + 1.0 and room > 0.5 else 0.0
    box(-half, half, recess, depth, ground, top)
    if attic:
        box(-half, half, recess + rng.uniform(1.5, 2.5), depth, top, height)
    if ground:
        # Ground floor bay by bay: shop fronts flush with the window wall, recessed doorways
        # (at least one), or an arcade along the whole front.
        bays = len(edges) - 1
        if rng.random() < 0.1:
            extra = np.full(bays, rng.uniform(1.8, 2.6))
        else:
            extra = np.where(rng.random(bays) < 0.25, rng.uniform(0.9, 1.6, bays), 0.0)
            if not extra.any():
                extra[rng.integers(bays)] = rng.uniform(0.9, 1.6)
        extra = np.minimum(extra, room)
        start = 0
        for k in range(1, bays + 1):  # runs of bays with the same depth: one box each
            if k == bays or extra[k] != extra[start]:
                box(edges[start], edges[k], recess + extra[start], depth, 0.0, ground, top=False)
                start = k
    if floors >= 2 and rng.random() < 0.4:
        out = rng.uniform(0.7, 1.2)
        railing = RAILING_COLOURS[rng.integers(len(RAILING_COLOURS))]
        columns = np.flatnonzero(rng.random(len(edges) - 1) < 0.6)
        last = floors - (2 if attic else 1)
        for floor in range(1, min(last, 6) + 1):
            z = floor * floor_h
            for c in columns:
                mid, w = (edges[c] + edges[c + 1]) / 2, 0.4 * (edges[c + 1] - edges[c])
                box(mid - w, mid + w, -out, recess, z - 0.15, z + 0.05, par=blank, top=False)
                rail = (mid - w, mid + w, -out, 0.08 - out, z + 0.05, z + 1.0, m.WALL, railing)
                box(*rail, top=False)
