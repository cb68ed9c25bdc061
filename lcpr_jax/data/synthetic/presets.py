"""Presets: which world and town layout, which passes over the route, and the conditions
(season, light, weather) of each pass."""

from __future__ import annotations

from dataclasses import dataclass

from lcpr_jax.errors import ConfigError


@dataclass(frozen=True)
class Condition:
    """Season and light of one pass.

    sun_azimuth_deg / sun_elevation_deg place the sun; sun_strength scales direct light
    (low when overcast); foliage is the fraction of canopy kept (winter trees are sparse).
    """

    season: str  # summer | autumn | winter
    sun_azimuth_deg: float
    sun_elevation_deg: float
    sun_colour: tuple
    sun_strength: float
    ambient: float
    sky_zenith: tuple
    sky_horizon: tuple
    foliage: float
    visibility: float = 350.0  # metres for 63 % haze (fog and rain: less)
    rain: float = 0.0  # 0-1: wet, dim road for the LiDAR, droplets, streaks in the image
    snow: float = 0.0  # 0-1: snow banks along the kerbs (winter)
    lights: float = 0.0  # 0-1: street lights and the car's headlights (dusk, night)
    fog: float = 0.0  # 0-1: the LiDAR loses far returns and sees fog close by


CONDITIONS = {
    "summer-noon": Condition(
        "summer", 150, 58, (1.0, 0.97, 0.9), 1.0, 0.42, (0.25, 0.45, 0.85), (0.7, 0.8, 0.92), 0.95
    ),
    "summer-evening": Condition(
        "summer", 265, 16, (1.0, 0.78, 0.55), 0.9, 0.32, (0.3, 0.4, 0.7), (0.95, 0.75, 0.55), 0.95
    ),
    "autumn-overcast": Condition(
        "autumn", 200, 40, (1.0, 1.0, 1.0), 0.25, 0.72, (0.55, 0.58, 0.62), (0.75, 0.76, 0.78), 0.7
    ),
    "winter-morning": Condition(
        "winter",
        120,
        11,
        (1.0, 0.9, 0.8),
        0.8,
        0.5,
        (0.45, 0.6, 0.85),
        (0.85, 0.87, 0.92),
        0.25,
        snow=1.0,
    ),
    "winter-overcast": Condition(
        "winter",
        180,
        25,
        (1.0, 1.0, 1.0),
        0.2,
        0.78,
        (0.62, 0.64, 0.68),
        (0.8, 0.81, 0.84),
        0.25,
        snow=0.8,
    ),
    # Dusk in the rain: low grey light, 140 m visibility, a wet road.
    "dusk-rain": Condition(
        "autumn",
        250,
        4,
        (1.0, 0.75, 0.55),
        0.1,
        0.4,
        (0.3, 0.32, 0.38),
        (0.52, 0.5, 0.52),
        0.7,
        visibility=140.0,
        rain=1.0,
        lights=0.5,
    ),
    # Night: no sun, a dark sky with the town's glow at the horizon, street lights and
    # headlights (the camera's auto exposure runs at its top gain).
    "night": Condition(
        "summer",
        0,
        -20,
        (1.0, 1.0, 1.0),
        0.0,
        0.025,
        (0.005, 0.007, 0.02),
        (0.05, 0.045, 0.05),
        0.95,
        visibility=250.0,
        lights=1.0,
    ),
    # Dusk: the sun just set, lights coming on.
    "dusk": Condition(
        "summer",
        280,
        1,
        (1.0, 0.6, 0.4),
        0.15,
        0.16,
        (0.12, 0.14, 0.3),
        (0.7, 0.45, 0.35),
        0.95,
        lights=0.6,
    ),
    # Fog: 60 m visibility, grey flat light; the LiDAR's far returns fade.
    "fog": Condition(
        "autumn",
        200,
        30,
        (1.0, 1.0, 1.0),
        0.08,
        0.7,
        (0.7, 0.71, 0.72),
        (0.74, 0.75, 0.76),
        0.7,
        visibility=60.0,
        fog=1.0,
    ),
}


@dataclass(frozen=True)
class Pass:
    """One drive over the route: `lateral` metres right of the centre line (in the travel
    direction), `reverse` for the opposite direction, its condition and which cars park."""

    lateral: float
    reverse: bool
    condition: str
    cars: int


@dataclass(frozen=True)
class Preset:
    world: str  # urban | waterway
    passes: tuple
    layout: str = "residential"  # towns: a name in layout.LAYOUTS


# Lane centres, metres right of the street centre: the right lane of the default two-lane
# street, and the lane 3.5 m to its left (the other lane, as when overtaking; on the
# four-lane arterial layout it is the inner lane and INNER_LANE + 3.5 the outer one).
INNER_LANE, OTHER_LANE = 1.75, -1.75


def _town_twice(
    second: str, lane: float = INNER_LANE, reverse: bool = False, layout: str = "residential"
) -> Preset:
    """A town loop driven at summer noon in the right lane, then again in light `second`, in
    lane `lane`, reversed or not."""
    first = Pass(INNER_LANE, False, "summer-noon", 0)
    return Preset("urban", (first, Pass(lane, reverse, second, 1)), layout=layout)


PRESETS = {
    # A loop driven twice the same way: evening light and re-parked cars on the second pass.
    "urban-loop": _town_twice("summer-evening"),
    # Forward, then the same loop in reverse (other side of the street), overcast autumn.
    "urban-reverse": _town_twice("autumn-overcast", reverse=True),
    # The second pass 3.5 m to the side, in the other lane, the same direction.
    "urban-offset": _town_twice("summer-evening", lane=OTHER_LANE),
    # The loop again in the rain at dusk: haze, a wet road, droplets and streaks.
    "urban-rain": _town_twice("dusk-rain"),
    # The loop again at night (headlights, street lights), at dusk and in fog.
    "urban-night": _town_twice("night"),
    "urban-dusk": _town_twice("dusk"),
    "urban-fog": _town_twice("fog"),
    # Other town layouts (layout.py), the loop driven twice.
    "suburban-loop": _town_twice("summer-evening", layout="suburban"),
    "arterial-loop": _town_twice("summer-evening", layout="arterial"),
    # An old town centre (curved streets of varying width, house fronts with recesses).
    "urban-organic": _town_twice("summer-evening", layout="organic"),
    # Two sessions of the same town (same seed): summer and winter, each a loop driven twice.
    "seasons-summer": _town_twice("summer-evening"),
    "seasons-winter": Preset(
        "urban",
        (
            Pass(INNER_LANE, False, "winter-morning", 2),
            Pass(INNER_LANE, False, "winter-overcast", 3),
        ),
    ),
    # A canal loop driven twice, the second pass 3 m to the side in evening light.
    "waterway": Preset(
        "waterway", (Pass(0.0, False, "summer-noon", 0), Pass(3.0, False, "summer-evening", 1))
    ),
}
# CLI shorthand: one name that writes several sessions as consecutive sequences.
PRESET_GROUPS = {"seasons": ("seasons-summer", "seasons-winter")}


def get_preset(name: str) -> Preset:
    if name not in PRESETS:
        raise ConfigError(f"synthetic preset {name!r}: expected one of {sorted(PRESETS)}")
    return PRESETS[name]
