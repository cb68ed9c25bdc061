"""Town layouts: how wide the streets are, how far back the houses stand, how big the
blocks are and what fills them.

The default, `residential`, is a street like KITTI 00's (Karlsruhe): two lanes with cars
parked along both kerbs, a sidewalk, hedges and house fronts 8 m from the street centre.
`arterial` is the four-lane street of the earlier worlds (fronts 11.5 m out), `suburban`
has low houses behind front gardens, open fields between them and longer blocks.
`organic` is an old town centre: curved streets of varying width meeting at any angle
(organic.py), irregular blocks, continuous rows of houses whose fronts have recesses
(facades.py: piers, doorways, balconies), which the other layouts get with `recesses`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lcpr_jax.errors import ConfigError


@dataclass(frozen=True)
class Street:
    """Cross section of a street: metres from its centre line, the same on both sides."""

    lanes: int  # lanes in all, half in each direction
    lane_width: float
    kerb: float  # where the road ends and the curb rises
    sidewalk: float  # back edge of the sidewalk (hedges and fences stand there)
    frontage: float  # building fronts start here
    parking: float  # centre line of the parked cars
    pole: float  # street lamps
    tree: float  # street trees

    def lane_lines(self) -> tuple:
        """Offsets of the dashed lines between lanes of one direction (none on two lanes)."""
        return tuple(self.lane_width * k for k in range(1, self.lanes // 2))

    def edge_line(self) -> float:
        """The solid line at the road's edge (between the lanes and the parking strip)."""
        return self.lane_width * self.lanes / 2

    def lane_centres(self) -> tuple:
        return tuple(self.lane_width * (k + 0.5) for k in range(self.lanes // 2))


@dataclass(frozen=True)
class Layout:
    """A town's streets and blocks: `gaps` (metres between street centres), the chance of
    each block style, of a gap in a row of houses, and of a front garden (`setback`).
    `plan` "grid" (straight streets at right angles) or "organic" (organic.py);
    `recesses`: house fronts with depth (facades.py) instead of flat boxes."""

    street: Street
    gaps: tuple = (32.0, 85.0)
    styles: dict = field(
        default_factory=lambda: {"park": 0.12, "low": 0.3, "mid": 0.3, "high": 0.1, "mixed": 0.18}
    )
    gap_chance: float = 0.22
    setback: tuple = (0.35, 4.0)  # chance of a front garden, its deepest metres
    plan: str = "grid"
    recesses: bool = False
    hills: float = 2.2  # metres: amplitude of the terrain (terrain.Terrain)
    camber: float = 0.02  # the road's fall from its crown to the gutter (terrain.CAMBER)


RESIDENTIAL = Street(2, 3.0, 5.5, 7.5, 8.0, 4.4, 6.0, 6.6)
ARTERIAL = Street(4, 3.5, 8.5, 11.0, 11.5, 7.7, 9.4, 10.2)
LAYOUTS = {
    "residential": Layout(
        RESIDENTIAL,
        styles={"park": 0.08, "low": 0.32, "mid": 0.42, "high": 0.04, "mixed": 0.14},
        gap_chance=0.16,
        setback=(0.3, 2.5),
    ),
    "arterial": Layout(ARTERIAL),
    "suburban": Layout(
        Street(2, 3.0, 5.0, 7.0, 9.0, 3.9, 5.5, 6.3),
        gaps=(55.0, 130.0),
        styles={"field": 0.3, "park": 0.1, "low": 0.6},
        gap_chance=0.3,
        setback=(0.85, 9.0),
    ),
    # Streets 0.8-1.3 times this cross section (organic.WIDTH); fronts jog back by up to
    # 1.5 m.
    "organic": Layout(
        Street(2, 3.0, 5.3, 7.1, 7.4, 4.3, 5.9, 6.5),
        gaps=(40.0, 70.0),
        styles={"park": 0.05, "low": 0.25, "mid": 0.5, "high": 0.05, "mixed": 0.15},
        gap_chance=0.1,
        setback=(0.4, 1.5),
        plan="organic",
        recesses=True,
        camber=0.03,  # setts and old asphalt drain by 3 % (the car rolls with it)
    ),
}
DEFAULT_LAYOUT = "residential"


def get_layout(name: str) -> Layout:
    if name not in LAYOUTS:
        raise ConfigError(f"synthetic layout {name!r}: expected one of {sorted(LAYOUTS)}")
    return LAYOUTS[name]
