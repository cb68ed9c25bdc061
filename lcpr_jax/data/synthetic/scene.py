"""Procedural worlds around a route: a town (streets, buildings, trees, poles, cars) or a canal.

A world is a static mesh plus what changes between passes (foliage, parked cars), built
from the world seed alone, so the same seed gives the same town. Towns follow a layout
(layout.py): the default residential two-lane streets, four-lane arterials, or suburbs
with front gardens and open fields.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from lcpr_jax.data.synthetic import facades, organic, street_life, terrain
from lcpr_jax.data.synthetic import meshes as m
from lcpr_jax.data.synthetic.layout import DEFAULT_LAYOUT, Layout, get_layout
from lcpr_jax.data.synthetic.routes import Polyline, Route, street_grid

MARGIN = 130.0  # world extent beyond the route: past the 80 m LiDAR range

FACADE_COLOURS = np.array(
    [
        [0.78, 0.72, 0.62],
        [0.62, 0.32, 0.24],
        [0.86, 0.85, 0.82],
        [0.55, 0.56, 0.58],
        [0.85, 0.76, 0.5],
        [0.45, 0.35, 0.28],
        [0.7, 0.62, 0.55],
        [0.52, 0.6, 0.66],
        [0.8, 0.55, 0.42],
        [0.66, 0.7, 0.58],
        [0.35, 0.36, 0.4],
        [0.9, 0.88, 0.75],
    ]
)
ROOF_COLOURS = np.array([[0.3, 0.3, 0.32], [0.45, 0.25, 0.2], [0.5, 0.5, 0.48], [0.25, 0.28, 0.3]])
CAR_COLOURS = np.array(
    [
        [0.8, 0.1, 0.1],
        [0.1, 0.2, 0.6],
        [0.9, 0.9, 0.92],
        [0.08, 0.08, 0.09],
        [0.5, 0.52, 0.55],
        [0.75, 0.75, 0.78],
        [0.2, 0.45, 0.25],
        [0.85, 0.65, 0.1],
        [0.35, 0.2, 0.15],
    ]
)
WALL_COLOURS = np.array([[0.6, 0.58, 0.55], [0.25, 0.4, 0.2], [0.5, 0.3, 0.22], [0.7, 0.7, 0.7]])
FOLIAGE_COLOURS = {
    "summer": np.array(
        [[0.2, 0.42, 0.12], [0.28, 0.5, 0.16], [0.16, 0.34, 0.14], [0.35, 0.48, 0.2]]
    ),
    "autumn": np.array(
        [[0.75, 0.45, 0.1], [0.62, 0.25, 0.08], [0.8, 0.65, 0.2], [0.45, 0.4, 0.15]]
    ),
    "winter": np.array(
        [[0.35, 0.3, 0.26], [0.42, 0.38, 0.33], [0.3, 0.27, 0.25], [0.4, 0.36, 0.3]]
    ),
}
HEIGHTS = {"low": (4.0, 10.0), "mid": (9.0, 20.0), "high": (18.0, 42.0), "mixed": (4.0, 30.0)}


class GridRoads:
    """Distance to the nearest street of a grid of streets x = xs[i] and y = ys[j]."""

    def __init__(self, xs, ys):
        self.xs, self.ys = np.asarray(xs), np.asarray(ys)

    @staticmethod
    def _nearest(values, lines):
        i = np.clip(np.searchsorted(lines, values), 1, len(lines) - 1)
        return np.minimum(np.abs(values - lines[i - 1]), np.abs(values - lines[i]))

    def query(self, xy):
        """Distance [n] to the nearest street centre and the coordinate along that street [n]."""
        dx = self._nearest(xy[:, 0], self.xs)
        dy = self._nearest(xy[:, 1], self.ys)
        along = np.where(dx < dy, xy[:, 1], xy[:, 0])
        return np.minimum(dx, dy), along


class PathRoads:
    """Distance to a road or canal centre line given as a Polyline."""

    def __init__(self, centreline: Polyline, step: float = 0.5):
        self.samples, self.s = centreline.dense(step)
        self.tree = cKDTree(self.samples)

    def query(self, xy):
        dist, idx = self.tree.query(xy, workers=1)
        return dist, self.s[idx]


@dataclass
class World:
    """What the sensors see. `trees` [T, 6]: x, y, trunk height, canopy radius, canopy
    height, ground z; `parking` [P, 6]: kerb-side slots x, y, yaw, outward normal (2, away
    from the street centre), parkable (1) or not (0), in organic towns [P, 7] with the
    street's width scale (organic.py). `roads` answers distance queries for the
    ground texture; `canal_half_width(along)` is set for the waterway. `layout` is the
    town's (layout.py: street widths, blocks); `route_xy` [N, 2] every frame's position,
    which traffic keeps clear of (no car is parked in the rig's path)."""

    kind: str
    seed: int
    static: m.Mesh
    trees: np.ndarray
    parking: np.ndarray
    roads: object
    water_level: float | None = None
    canal_half_width: object = None
    terrain: object = None  # terrain.Terrain; None: flat
    layout: Layout = None
    route_xy: np.ndarray = None
    lamps: np.ndarray = None  # [L, 3] street lamp heads (lit at dusk and night)

    def __post_init__(self):
        if self.layout is None:
            self.layout = get_layout(DEFAULT_LAYOUT)

    @property
    def street(self):
        return self.layout.street

    def ground_height(self, xy) -> np.ndarray:
        """Ground height [n] at xy [n, 2] (0 on flat ground)."""
        if self.terrain is None:
            return np.zeros(len(xy))
        return terrain.ground_height(self.kind, self.terrain, self.roads, xy)

    def raise_to_ground(self, mesh: m.Mesh) -> m.Mesh:
        return mesh if self.terrain is None else terrain.raise_mesh(mesh, self.ground_height)

    def dynamic(self, condition, cars: int) -> m.Mesh:
        """Foliage for the condition's season and the parked cars of draw `cars`."""
        return self.raise_to_ground(self._dynamic(condition, cars))

    def _dynamic(self, condition, cars: int) -> m.Mesh:
        b = m.MeshBuilder()
        colours = FOLIAGE_COLOURS[condition.season]
        for i, (x, y, trunk, radius, height, z0) in enumerate(self.trees):
            # Same rng per tree in every condition: sparse winter canopies are subsets of summer's.
            rng = np.random.default_rng([self.seed, 303, i])
            colour = colours[rng.integers(len(colours))] * rng.uniform(0.8, 1.15)
            centre = (x, y, z0 + trunk + 0.55 * height)
            m.add_blob(
                b,
                centre,
                (radius, radius, height * 0.6),
                rng,
                m.FOLIAGE,
                np.clip(colour, 0, 1),
                keep=condition.foliage,
                lumpiness=0.35,
            )
            if condition.season == "winter":  # a bare crown: its branches show
                twigs = np.random.default_rng([self.seed, 306, i])
                for _ in range(5):
                    a, r = twigs.uniform(0, 2 * np.pi), twigs.uniform(0.2, 0.8) * radius
                    m.add_cylinder(
                        b,
                        x + r * np.cos(a),
                        y + r * np.sin(a),
                        0.05,
                        z0 + trunk,
                        z0 + trunk + twigs.uniform(0.5, 1.0) * height,
                        m.TRUNK,
                        (0.3, 0.24, 0.18),
                        sides=4,
                    )
        if len(self.parking):
            slots = self.parking[self.parking[:, 5] > 0]
            stay = np.random.default_rng([self.seed, 404]).random(len(slots))
            draw = np.random.default_rng([self.seed, 405, cars]).random((len(slots), 3))
            for i, (x, y, yaw) in enumerate(slots[:, :3]):
                # Long-term parkers (stay < 0.45) are there on every pass; the rest come and
                # go (half the other slots are taken on any one pass).
                if stay[i] < 0.45:
                    key, shift = stay[i] / 0.45, 0.0
                elif draw[i, 0] < 0.5:
                    key, shift = draw[i, 1], (draw[i, 2] - 0.5) * 2.0
                else:
                    continue
                colour = CAR_COLOURS[int(key * 997) % len(CAR_COLOURS)]
                _add_car(b, x + shift * np.cos(yaw), y + shift * np.sin(yaw), yaw, colour, key)
            street_life.add(b, self.seed, self.parking, condition, cars, self)
        return b.build()


def _add_car(b, x, y, yaw, colour, key=0.5):
    """A car; `key` in [0, 1) picks its body: small car, saloon, estate or van."""
    length, height = [(3.7, 1.4), (4.3, 1.45), (4.7, 1.5), (5.2, 2.1)][int(key * 4) % 4]
    c, s = np.cos(yaw), np.sin(yaw)
    m.add_box(b, (x, y), (length, 1.8), 0.25, 1.0, yaw, m.CAR, colour)
    m.add_box(
        b,
        (x - 0.25 * c, y - 0.25 * s),
        (length - 2.0, 1.6),
        1.0,
        height,
        yaw,
        m.CAR_GLASS,
        (0.12, 0.14, 0.17),
        top_material=m.CAR,
        top_colour=colour,
    )


LAMP_HEIGHT = 6.7


def _add_pole(b, x, y, toward):
    """A street lamp: pole plus an arm over the road in direction `toward` (radians);
    returns where its lamp hangs (x, y)."""
    m.add_cylinder(b, x, y, 0.12, 0.0, 7.0, m.POLE, (0.4, 0.42, 0.45), sides=6)
    m.add_box(
        b,
        (x + 0.8 * np.cos(toward), y + 0.8 * np.sin(toward)),
        (1.8, 0.2),
        6.8,
        7.0,
        toward,
        m.POLE,
        (0.4, 0.42, 0.45),
    )
    return x + 1.6 * np.cos(toward), y + 1.6 * np.sin(toward)


def _add_trunk(b, tree):
    x, y, trunk, _, _, z0 = tree
    # Starts below its ground z: bank heights undulate under the trees.
    m.add_cylinder(
        b,
        x,
        y,
        0.16 + 0.04 * trunk / 3.0,
        z0 - 0.4,
        z0 + trunk + 0.5,
        m.TRUNK,
        (0.3, 0.22, 0.15),
        sides=6,
    )


def _tree(rng, x, y, z0=0.0, scale=1.0):
    trunk = rng.uniform(1.8, 3.5) * scale
    radius = rng.uniform(1.6, 3.8) * scale
    return (x, y, trunk, radius, radius * rng.uniform(1.1, 1.8), z0)


def _building(b, rng, centre, along, depth, yaw, height, palette_shift, front=None):
    """A house: a box with windows, or with `front` (unit vector [2] toward its street) a
    front with recesses (facades.py; the same draws from `rng`, so the town is the same)."""
    colour = FACADE_COLOURS[(rng.integers(len(FACADE_COLOURS)) + palette_shift) % 12]
    colour = np.clip(colour * rng.uniform(0.85, 1.1), 0, 1)
    roof = ROOF_COLOURS[rng.integers(len(ROOF_COLOURS))]
    style = rng.choice(3, p=[0.7, 0.2, 0.1])  # 0 windows, 1 ribbon windows, 2 blank (warehouse)
    params = (rng.uniform(2.3, 4.2), rng.uniform(2.9, 3.7), style)
    if front is not None and style != 2:  # warehouses stay flat
        facades.add_recessed_house(
            b, centre, along, depth, yaw, height, colour, roof, params, front
        )
        return
    m.add_box(
        b,
        centre,
        (along, depth),
        0.0,
        height,
        yaw,
        m.FACADE,
        colour,
        params,
        top_material=m.ROOF,
        top_colour=roof,
    )


def _frontage(b, trees, rng, origin, direction, inward, length, depth_max, style, layout, ok=None):
    """Buildings, gaps, trees and walls along one street side, fronts facing the street.

    origin [2]: start of the side at the frontage line; direction / inward: unit vectors
    along the street and away from it; `ok(points [k, 2])` rejects footprints on roads.
    """
    yaw = np.arctan2(direction[1], direction[0])
    lo, hi = HEIGHTS[style]
    shift = int(rng.integers(12))
    s = rng.uniform(0.0, 4.0)
    while s < length - 3.0:
        if rng.random() < layout.gap_chance:  # a gap: garden trees, a wall, or nothing
            gap = min(rng.uniform(4.0, 16.0), length - s)
            kind = rng.random()
            if kind < 0.5:
                for _ in range(int(rng.integers(1, 4))):
                    p = origin + direction * (s + rng.uniform(0, gap)) + inward * rng.uniform(2, 9)
                    if ok is None or ok(p[None])[0]:
                        trees.append(_tree(rng, p[0], p[1]))
            elif kind < 0.75:
                p = origin + direction * (s + gap / 2) + inward * 0.3
                if ok is None or ok(p[None])[0]:
                    m.add_box(
                        b,
                        p,
                        (gap, 0.4),
                        0.0,
                        rng.uniform(0.8, 2.2),
                        yaw,
                        m.WALL,
                        WALL_COLOURS[rng.integers(len(WALL_COLOURS))],
                    )
            s += gap
            continue
        width = min(rng.uniform(7.0, 26.0), length - s)
        depth = rng.uniform(min(8.0, depth_max), depth_max)
        chance, deepest = layout.setback
        setback = rng.uniform(0.0, deepest) if rng.random() < chance else 0.0
        height = rng.uniform(lo, hi)
        centre = origin + direction * (s + width / 2) + inward * (setback + depth / 2)
        if ok is not None:
            corners = np.array(
                [
                    centre + su * direction * width / 2 + sd * inward * depth / 2
                    for su in (-1, 1)
                    for sd in (-1, 1)
                ]
                + [centre]
            )
            if not ok(corners).all():
                s += width
                continue
        front = -inward if layout.recesses else None
        _building(b, rng, centre, width, depth, yaw, height, shift, front)
        s += width


def _street_furniture(
    b, trees, parking, rng, start, direction, length, street, ok=None, lamps=None
):
    """Poles, street trees and parking spots along both sides of a street segment.

    start [2]: the segment's start on the street centre; `ok` as in `_frontage`.
    """
    normal = np.array([-direction[1], direction[0]])
    yaw = np.arctan2(direction[1], direction[0])
    tree_lined = rng.random() < 0.6
    for side in (-1.0, 1.0):
        s = rng.uniform(5.0, 20.0)
        while s < length:
            p = start + direction * s + side * normal * street.pole
            if ok is None or ok(p[None])[0]:
                head = _add_pole(b, p[0], p[1], np.arctan2(-side * normal[1], -side * normal[0]))
                if lamps is not None:
                    lamps.append(head)
            s += rng.uniform(22.0, 40.0)
        if tree_lined:
            s = rng.uniform(3.0, 10.0)
            while s < length:
                p = start + direction * s + side * normal * street.tree
                if ok is None or ok(p[None])[0]:
                    trees.append(_tree(rng, p[0], p[1], scale=0.8))
                s += rng.uniform(8.0, 16.0)
        s = rng.uniform(2.0, 6.0)
        while s < length:
            p = start + direction * s + side * normal * street.parking
            parkable = rng.random() < 0.7  # the rest: driveways, hydrants, bus stops
            if ok is None or ok(p[None], street.parking - 0.5)[0]:
                parking.append((p[0], p[1], yaw, *(side * normal), parkable))
            s += 6.0


def _ground_plane(b, lo, hi, z=0.0, material=m.GROUND, colour=(0.5, 0.5, 0.5)):
    v = [[lo[0], lo[1], z], [hi[0], lo[1], z], [hi[0], hi[1], z], [lo[0], hi[1], z]]
    b.add(v, [[0, 1, 2], [0, 2, 3]], material, colour)


def _ground(b, lo, hi, cell=1.0, outer=200.0):
    """Ground of a town: a 1 m grid over lo..hi [2] (it takes the hills and curbs) and a
    coarse 8 m grid around it out to `outer` metres (the camera's horizon)."""
    v, t = terrain.ground_grid(lo, hi, cell)
    b.add(v, t, m.GROUND, (0.5, 0.5, 0.5))
    lo_out, hi_out = lo - outer, hi + outer
    strips = [
        ((lo_out[0], lo_out[1]), (hi_out[0], lo[1])),
        ((lo_out[0], hi[1]), (hi_out[0], hi_out[1])),
        ((lo_out[0], lo[1]), (lo[0], hi[1])),
        ((hi[0], lo[1]), (hi_out[0], hi[1])),
    ]
    for a, c in strips:
        v, t = terrain.ground_grid(np.array(a), np.array(c), 8.0)
        b.add(v, t, m.GROUND, (0.5, 0.5, 0.5))


def _finish(kind, seed, b, trees, parking, roads, route=None, lamps=(), **kw) -> World:
    trees = np.array(trees, np.float64).reshape(-1, 6)
    for tree in trees:
        _add_trunk(b, tree)
    parking = np.asarray(parking, np.float64)
    parking = parking.reshape(-1, parking.shape[1] if parking.ndim == 2 else 6)
    hills = None if kind == "waterway" or route is None else route.terrain
    route_xy = None if route is None else _driven_path(route)
    world = World(
        kind, seed, b.build(), trees, parking, roads, terrain=hills, route_xy=route_xy, **kw
    )
    world.static = world.raise_to_ground(world.static)
    lamps = np.array(lamps, np.float64).reshape(-1, 2)
    world.lamps = np.c_[lamps, world.ground_height(lamps) + LAMP_HEIGHT].astype(np.float32)
    return world


def _driven_path(route: Route, step: float = 0.5) -> np.ndarray:
    """Points [K, 2] every `step` metres between consecutive frames of each pass."""
    out = [route.positions]
    same = np.flatnonzero(np.diff(route.pass_index) == 0)
    if len(same):
        a, b = route.positions[same], route.positions[same + 1]
        gap = np.linalg.norm(b - a, axis=1)
        for k in range(1, int(np.ceil(gap.max() / step))):
            frac = np.minimum(k * step / np.maximum(gap, 1e-9), 1.0)[:, None]
            out.append(a + frac * (b - a))
    return np.concatenate(out)


def _pick_style(rng, layout: Layout) -> str:
    names = list(layout.styles)
    p = np.array([layout.styles[n] for n in names])
    return str(rng.choice(names, p=p / p.sum()))


def build_urban_grid(seed: int, route: Route, layout: Layout | None = None) -> World:
    """The seed's town on its street grid, filled in around the route."""
    layout = layout or get_layout(DEFAULT_LAYOUT)
    street = layout.street
    front = street.frontage
    xs, ys = street_grid(seed, layout.gaps)
    pts = route.centreline.points
    lo, hi = pts.min(0) - MARGIN, pts.max(0) + MARGIN
    b, trees, parking, lamps = m.MeshBuilder(), [], [], []
    _ground(b, lo, hi)
    for i in range(len(xs) - 1):
        for j in range(len(ys) - 1):
            x0, x1, y0, y1 = xs[i], xs[i + 1], ys[j], ys[j + 1]
            if x1 < lo[0] or x0 > hi[0] or y1 < lo[1] or y0 > hi[1]:
                continue
            # Each block has its own rng, so the town does not depend on the route's extent.
            rng = np.random.default_rng([seed, 7, i, j])
            _block(b, trees, rng, x0 + front, x1 - front, y0 + front, y1 - front, layout)
            # Street segments along the block's bottom (y = y0) and left (x = x0) edges.
            seg = front + 2.0
            for start, direction, length in (
                ((x0 + seg, y0), (1.0, 0.0), x1 - x0 - 2 * seg),
                ((x0, y0 + seg), (0.0, 1.0), y1 - y0 - 2 * seg),
            ):
                _street_furniture(
                    b,
                    trees,
                    parking,
                    rng,
                    np.array(start),
                    np.array(direction),
                    length,
                    street,
                    lamps=lamps,
                )
    roads = GridRoads(xs, ys)
    return _finish("urban", seed, b, trees, parking, roads, route, lamps, layout=layout)


def _block(b, trees, rng, x0, x1, y0, y1, layout):
    w, h = x1 - x0, y1 - y0
    if w < 4.0 or h < 4.0:
        return
    style = _pick_style(rng, layout)
    if style == "park":
        for _ in range(int(w * h / rng.uniform(60.0, 160.0))):
            trees.append(_tree(rng, rng.uniform(x0, x1), rng.uniform(y0, y1), scale=1.2))
        return
    if style == "field":  # open land: a few trees along a hedgerow far from the street
        for _ in range(int(rng.integers(0, 4))):
            trees.append(_tree(rng, rng.uniform(x0, x1), y1 - rng.uniform(0, 5), scale=1.1))
        return
    # Bottom and top rows run the full width; the left and right rows stop short of their
    # deepest buildings, so no two buildings share a face (coplanar faces flicker).
    across = max(min(20.0, h / 2), 3.0)
    inner = h - 2 * across
    sides = [((x0, y0), (1, 0), (0, 1), w, across), ((x1, y1), (-1, 0), (0, -1), w, across)]
    if inner > 5.0:
        side_depth = max(min(20.0, w / 2), 3.0)
        sides += [
            ((x1, y0 + across), (0, 1), (-1, 0), inner, side_depth),
            ((x0, y1 - across), (0, -1), (1, 0), inner, side_depth),
        ]
    for origin, direction, inward, length, depth_max in sides:
        _frontage(
            b,
            trees,
            rng,
            np.array(origin, float),
            np.array(direction, float),
            np.array(inward, float),
            length,
            depth_max,
            style,
            layout,
        )


def _clearance(roads, clear):
    def ok(points, limit=clear):
        return roads.query(np.asarray(points, np.float64))[0] >= limit

    return ok


def build_urban_route(seed: int, route: Route, layout: Layout | None = None) -> World:
    """A town along an arbitrary route (e.g. a KITTI pose file): the route is the street."""
    layout = layout or get_layout(DEFAULT_LAYOUT)
    street = layout.street
    front = street.frontage
    roads = PathRoads(route.centreline)
    pts = route.centreline.points
    lo, hi = pts.min(0) - MARGIN, pts.max(0) + MARGIN
    b, trees, parking, lamps = m.MeshBuilder(), [], [], []
    _ground(b, lo, hi)
    ok = _clearance(roads, front - 0.5)
    piece = 120.0  # metres of street with one style
    line = route.centreline
    for k in range(int(np.ceil(line.length / piece))):
        rng = np.random.default_rng([seed, 8, k])
        style = _pick_style(rng, layout)
        s0, s1 = k * piece, min((k + 1) * piece, line.length)
        # Short straight pieces follow the curve; each gets its own frontage on both sides.
        for a in np.arange(s0, s1, 30.0):
            seg = min(30.0, s1 - a)
            (p0, t0), (p1, _) = [(p[0], t[0]) for p, t in (line.at([a]), line.at([a + seg]))]
            direction = (p1 - p0) / max(np.linalg.norm(p1 - p0), 1e-6)
            normal = np.array([-direction[1], direction[0]])
            if style not in ("park", "field"):
                for side in (-1.0, 1.0):
                    _frontage(
                        b,
                        trees,
                        rng,
                        p0 + side * normal * front,
                        direction,
                        side * normal,
                        seg,
                        16.0,
                        style,
                        layout,
                        ok=ok,
                    )
            elif style == "park":
                for _ in range(int(seg / 5)):
                    p = (
                        p0
                        + direction * rng.uniform(0, seg)
                        + normal * rng.choice([-1, 1]) * rng.uniform(front, front + 25)
                    )
                    if ok(p[None])[0]:
                        trees.append(_tree(rng, p[0], p[1], scale=1.2))
            _street_furniture(
                b,
                trees,
                parking,
                rng,
                p0,
                direction,
                seg,
                street,
                ok=_clearance(roads, street.pole - 0.5),
                lamps=lamps,
            )
    return _finish("urban", seed, b, trees, parking, roads, route, lamps, layout=layout)


def _organic_frontage(b, trees, rng, line, side, front, style, layout, ok):
    """Houses along one side (`side` +-1: left, right of `line`) of a curved street, fronts
    `front` metres from its centre: each house square to the chord it spans."""
    lo, hi = HEIGHTS[style]
    shift = int(rng.integers(12))
    s = rng.uniform(0.0, 3.0)
    while s < line.length - 3.0:
        if rng.random() < layout.gap_chance:  # a gap: a tree or two, or a wall
            gap = rng.uniform(3.0, 10.0)
            (p,), (t,) = line.at([s + gap / 2])
            out = side * np.array([-t[1], t[0]])
            if rng.random() < 0.6:
                q = p + out * (front + rng.uniform(2.0, 6.0))
                if ok(q[None])[0]:
                    trees.append(_tree(rng, q[0], q[1]))
            elif ok((p + out * (front + 0.3))[None])[0]:
                wall = WALL_COLOURS[rng.integers(len(WALL_COLOURS))]
                q = p + out * (front + 0.3)
                height = rng.uniform(1.5, 3.0)
                m.add_box(b, q, (gap, 0.4), 0.0, height, np.arctan2(t[1], t[0]), m.WALL, wall)
            s += gap
            continue
        width = min(rng.uniform(6.0, 18.0), line.length - s)
        depth = rng.uniform(8.0, 16.0)
        chance, deepest = layout.setback
        setback = rng.uniform(0.0, deepest) if rng.random() < chance else 0.0
        height = rng.uniform(lo, hi)
        (p0, p1), _ = line.at([s, s + width])
        chord = p1 - p0
        direction = chord / max(np.linalg.norm(chord), 1e-9)
        inward = side * np.array([-direction[1], direction[0]])
        centre = (p0 + p1) / 2 + inward * (front + setback + depth / 2)
        corners = np.array(
            [
                centre + su * direction * width / 2 + sd * inward * depth / 2
                for su in (-1, 1)
                for sd in (-1, 1)
            ]
            + [centre]
        )
        if ok(corners).all():
            yaw = np.arctan2(direction[1], direction[0])
            front_dir = -inward if layout.recesses else None
            _building(b, rng, centre, width, depth, yaw, height, shift, front_dir)
        s += width


def _organic_furniture(b, trees, parking, lamps, rng, line, scale, street, roads):
    """Poles, street trees and parking slots along both sides of a curved street, clear of
    its junctions; slots carry the street's width scale (World.parking's 7th column)."""
    margin = scale * street.frontage + 3.0

    def ok(points, limit):
        return roads.query(points)[0] >= limit

    tree_lined = scale >= 1.05 and rng.random() < 0.6
    parkable_street = scale >= organic.NARROW
    for side in (-1.0, 1.0):

        def at(s, offset, side=side):
            p, t = line.at(np.atleast_1d(s))
            out = side * np.stack([-t[:, 1], t[:, 0]], 1)
            return p + out * offset * scale, out, np.arctan2(t[:, 1], t[:, 0])

        s = margin + rng.uniform(2.0, 15.0)
        while s < line.length - margin:
            p, out, _ = at(s, street.pole)
            if ok(p, street.pole - 0.5)[0]:
                head = _add_pole(b, p[0, 0], p[0, 1], np.arctan2(-out[0, 1], -out[0, 0]))
                lamps.append(head)
            s += rng.uniform(22.0, 40.0)
        if tree_lined:
            s = margin + rng.uniform(0.0, 8.0)
            while s < line.length - margin:
                p, _, _ = at(s, street.tree)
                if ok(p, street.tree - 0.5)[0]:
                    trees.append(_tree(rng, p[0, 0], p[0, 1], scale=0.8))
                s += rng.uniform(8.0, 16.0)
        s = margin + rng.uniform(0.0, 4.0)
        while s < line.length - margin:
            p, out, yaw = at(s, street.parking)
            parkable = parkable_street and rng.random() < 0.7
            # On its own street's parking line as the ground has it (not where two meet).
            if abs(roads.query(p)[0][0] - street.parking) < 0.2:
                parking.append((p[0, 0], p[0, 1], yaw[0], *out[0], parkable, scale))
            s += 6.0


def build_urban_organic(seed: int, route: Route, layout: Layout) -> World:
    """The seed's organic town (organic.py) around the route: houses along both sides of
    every street, squared to the curve piece by piece, none on another street."""
    street = layout.street
    net = organic.network(seed, layout.gaps)
    pts = route.centreline.points
    lo, hi = pts.min(0) - MARGIN, pts.max(0) + MARGIN
    near = {
        key: value
        for key, value in net.streets.items()
        if (value[0].max(0) >= lo - 40.0).all() and (value[0].min(0) <= hi + 40.0).all()
    }
    roads = organic.NetworkRoads(list(near.values()))

    def ok(points, limit=street.frontage - 0.5):
        return roads.query(np.asarray(points, np.float64))[0] >= limit

    b, trees, parking, lamps = m.MeshBuilder(), [], [], []
    _ground(b, lo, hi)
    for key, (points, scale) in near.items():
        rng = np.random.default_rng([seed, 141, *key])
        line = Polyline(points, closed=False)
        style = _pick_style(rng, layout)
        for side in (-1.0, 1.0):
            if style == "park":
                for _ in range(int(line.length / 6.0)):
                    (p,), (t,) = line.at([rng.uniform(0.0, line.length)])
                    q = p + side * np.array([-t[1], t[0]]) * rng.uniform(8.0, 25.0)
                    if ok(q[None])[0]:
                        trees.append(_tree(rng, q[0], q[1], scale=1.2))
            else:
                front = scale * street.frontage
                _organic_frontage(b, trees, rng, line, side, front, style, layout, ok)
        _organic_furniture(b, trees, parking, lamps, rng, line, scale, street, roads)
    parking = np.array(parking, np.float64).reshape(-1, 7)
    return _finish("urban", seed, b, trees, parking, roads, route, lamps, layout=layout)


def build_waterway(seed: int, route: Route) -> World:
    """A canal along the route: water at z = 0, banks with sparse vegetation and sheds."""
    roads = PathRoads(route.centreline)
    rng = np.random.default_rng([seed, 9])
    # Narrower canals on small loops, so the island inside stays (radius ~ length / 2 pi).
    limit = 0.3 * route.centreline.length / (2 * np.pi) if route.centreline.closed else 18.0
    base = min(rng.uniform(14.0, 18.0), max(limit, 5.0))
    amp = min(rng.uniform(2.0, 4.0), 0.2 * base)
    period, phase = rng.uniform(150.0, 300.0), rng.uniform(0, 2 * np.pi)
    bank = rng.uniform(0.7, 1.3)

    def half_width(along):
        return base + amp * np.sin(2 * np.pi * along / period + phase)

    pts = route.centreline.points
    lo, hi = pts.min(0) - MARGIN, pts.max(0) + MARGIN
    b, trees, parking = m.MeshBuilder(), [], []
    # Banks as a height field: below the water inside the canal, a slope, then flat land.
    cell = 1.5
    gx = np.arange(lo[0], hi[0] + cell, cell)
    gy = np.arange(lo[1], hi[1] + cell, cell)
    xx, yy = np.meshgrid(gx, gy)
    grid = np.stack([xx.ravel(), yy.ravel()], 1)
    dist, along = roads.query(grid)
    edge = dist - half_width(along)
    z = np.interp(edge, [-4.0, 0.5, 2.5], [-1.5, 0.2, bank])
    z = z + 0.25 * np.sin(grid[:, 0] / 17.0) * np.sin(grid[:, 1] / 13.0) * (edge > 3)
    nx, ny = len(gx), len(gy)
    idx = np.arange(nx * ny).reshape(ny, nx)
    a, b_, c, d = (
        idx[:-1, :-1].ravel(),
        idx[:-1, 1:].ravel(),
        idx[1:, 1:].ravel(),
        idx[1:, :-1].ravel(),
    )
    tris = np.concatenate([np.stack([a, b_, c], 1), np.stack([a, c, d], 1)])
    b.add(np.c_[grid, z], tris, m.GROUND, (0.5, 0.5, 0.5))
    _ground_plane(b, lo, hi, 0.0, m.WATER, (0.1, 0.2, 0.22))
    # Vegetation and buildings along both banks, sparse: most of a scan is empty water.
    line = route.centreline
    for s in np.arange(0.0, line.length, 8.0):
        (p,), (t,) = line.at([s])
        normal = np.array([-t[1], t[0]])
        w = half_width(s)
        for side in (-1.0, 1.0):
            r = rng.random(4)
            if r[0] < 0.35:
                for _ in range(int(rng.integers(1, 6))):
                    e = rng.uniform(1.5, 22.0)
                    q = p + t * rng.uniform(-4, 4) + side * normal * (w + e)
                    if roads.query(q[None])[0][0] >= w + 1.0:
                        trees.append(_tree(rng, q[0], q[1], z0=bank, scale=rng.uniform(0.7, 1.3)))
            if r[1] < 0.4:
                q = p + side * normal * (w + rng.uniform(0.5, 3.0))
                trees.append(
                    (q[0], q[1], 0.0, rng.uniform(0.6, 1.4), rng.uniform(0.8, 1.6), bank - 0.6)
                )
            if r[2] < 0.1:
                q = p + side * normal * (w + rng.uniform(14.0, 40.0))
                if roads.query(q[None])[0][0] >= w + 10.0:
                    _building(
                        b,
                        rng,
                        q,
                        rng.uniform(6, 14),
                        rng.uniform(6, 12),
                        np.arctan2(t[1], t[0]),
                        bank + rng.uniform(3.5, 9.0),
                        0,
                    )
            if r[3] < 0.04:  # a jetty on posts
                q = p + side * normal * (w - 1.5)
                m.add_box(
                    b, q, (3.0, 5.0), 0.55, 0.75, np.arctan2(t[1], t[0]), m.WALL, (0.45, 0.33, 0.22)
                )
    return _finish(
        "waterway", seed, b, trees, parking, roads, water_level=0.0, canal_half_width=half_width
    )


def build_world(kind: str, seed: int, route: Route, grid: bool, layout=DEFAULT_LAYOUT) -> World:
    """The world of `kind` (urban | waterway) around `route`; towns in `layout` (a name in
    layout.LAYOUTS or a Layout)."""
    if kind == "waterway":
        return build_waterway(seed, route)
    layout = get_layout(layout) if isinstance(layout, str) else layout
    if grid and layout.plan == "organic":
        return build_urban_organic(seed, route, layout)
    if grid:
        return build_urban_grid(seed, route, layout)
    return build_urban_route(seed, route, layout)
