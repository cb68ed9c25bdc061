"""Presets: which world, which passes over the route, and the conditions of each pass."""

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
        "winter", 120, 11, (1.0, 0.9, 0.8), 0.8, 0.5, (0.45, 0.6, 0.85), (0.85, 0.87, 0.92), 0.25
    ),
    "winter-overcast": Condition(
        "winter", 180, 25, (1.0, 1.0, 1.0), 0.2, 0.78, (0.62, 0.64, 0.68), (0.8, 0.81, 0.84), 0.25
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


INNER_LANE, OUTER_LANE = 1.75, 5.25  # lane centres of a four-lane street, metres
PRESETS = {
    # A loop driven twice the same way: evening light and re-parked cars on the second pass.
    "urban-loop": Preset(
        "urban",
        (Pass(INNER_LANE, False, "summer-noon", 0), Pass(INNER_LANE, False, "summer-evening", 1)),
    ),
    # Forward, then the same loop in reverse (other side of the street), overcast autumn.
    "urban-reverse": Preset(
        "urban",
        (Pass(INNER_LANE, False, "summer-noon", 0), Pass(INNER_LANE, True, "autumn-overcast", 1)),
    ),
    # The second pass in the outer lane, 3.5 m to the side.
    "urban-offset": Preset(
        "urban",
        (Pass(INNER_LANE, False, "summer-noon", 0), Pass(OUTER_LANE, False, "summer-evening", 1)),
    ),
    # The loop again in the rain at dusk: haze, a wet road, droplets and streaks.
    "urban-rain": Preset(
        "urban",
        (Pass(INNER_LANE, False, "summer-noon", 0), Pass(INNER_LANE, False, "dusk-rain", 1)),
    ),
    # Two sessions of the same town (same seed): summer and winter, each a loop driven twice.
    "seasons-summer": Preset(
        "urban",
        (Pass(INNER_LANE, False, "summer-noon", 0), Pass(INNER_LANE, False, "summer-evening", 1)),
    ),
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
