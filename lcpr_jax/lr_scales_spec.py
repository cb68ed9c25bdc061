"""The spelling of `train.lr_scales` ("image_*:0.1, fusion:3"): parsed for the optimiser
(train/module_lr.py) and spelled one way for the resume fingerprint (runs/), so it sits
below both."""

from __future__ import annotations

import math

from lcpr_jax.errors import ConfigError

_EXAMPLE = 'expected "pattern:scale" pairs separated by commas, e.g. "image_*:0.1"'


def parse_lr_scales(spec: str) -> tuple[tuple[str, float], ...]:
    """(pattern, scale) pairs of `train.lr_scales`; "" gives none. ConfigError naming the
    value when a pair is malformed or a scale is not a finite number >= 0."""
    pairs = []
    for item in (p.strip() for p in str(spec or "").split(",")):
        if not item:
            continue
        pattern, sep, value = item.rpartition(":")
        try:
            scale = float(value)
        except ValueError:
            scale = math.nan
        if not sep or not pattern.strip() or not (math.isfinite(scale) and scale >= 0):
            raise ConfigError(f"train.lr_scales={spec!r}: {item!r} is not valid, {_EXAMPLE}")
        pairs.append((pattern.strip(), scale))
    return tuple(pairs)


def canonical_lr_scales(spec: str) -> str:
    """`spec` spelled one way ("image_*: 0.10" -> "image_*:0.1"), so that a resumed run is
    compared by its scales, not by how they were typed."""
    return ",".join(f"{pattern}:{scale:.12g}" for pattern, scale in parse_lr_scales(spec))
