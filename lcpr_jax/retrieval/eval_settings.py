"""The eval section's numbers, checked before any checkpoint is read or frame embedded
(by evaluate.py, the loop tools, and training for its validation; the whitening powers
to choose from are checked by `evaluation.whitening_choice.whitening_powers`).

Each used to be read where it is used: a zero batch size or a negative min_gap stopped
with a traceback in the search, a fitness above 1 or a negative radius ran to the end
and printed a table of zeros as if it were a result.
"""

from __future__ import annotations

import math

from lcpr_jax.errors import ConfigError, checked_count

# key -> (lowest, highest, whether the lowest is allowed, what the value is, what 0 means).
_RANGES = {
    "d_pos": (0.0, math.inf, False, "a radius in metres", ""),
    "verify_fitness": (0.0, 1.0, True, "a share of matched points", ""),
    "verify_voxel": (0.0, math.inf, False, "a voxel size in metres", ""),
    "verify_stop_fitness": (0.0, 1.0, True, "a share of matched points", "off"),
    "verify_max_sc_distance": (0.0, math.inf, True, "a Scan Context distance", "off"),
    "verify_translation_weight": (0.0, math.inf, True, "a weight per metre", "by fitness alone"),
    "verify_min_constraint": (0.0, math.inf, True, "a constraint strength", "off"),
    "whiten_power": (-1.0, 0.0, True, "an eigenvalue power", "off; -0.5: full whitening"),
}
# Integer keys -> (lowest value, what the count counts).
_COUNTS = {
    "min_gap": (0, "frames between a query and its candidates"),
    "batch_size": (1, "frames a batch"),
    "verify_top_k": (0, "candidates to register (0: off)"),
    "sequence_length": (0, "frames (0 or 1: off)"),
    "whiten_dims": (0, "principal directions kept (0: all)"),
}


def check_eval_settings(eval_config) -> None:
    """ConfigError naming the first eval key whose value cannot mean what it says. A key a
    run saved before it existed is skipped (its reader's default applies)."""
    e = eval_config
    for key, (low, high, low_allowed, what, zero) in _RANGES.items():
        if key not in e or e[key] is None:
            continue
        value = float(e[key])
        if not (low <= value <= high) or (value == low and not low_allowed):  # NaN too
            if high < math.inf:
                bounds = f"in [{low:g}, {high:g}]"
            else:
                bounds = f"of {low:g} or more" if low_allowed else f"above {low:g}"
            note = f" (0: {zero})" if zero else ""
            raise ConfigError(f"eval.{key}={value}: expected {what} {bounds}{note}")
    for key, (low, what) in _COUNTS.items():
        if key in e and e[key] is not None and int(e[key]) < low:
            raise ConfigError(f"eval.{key}={e[key]}: expected {low} or more ({what})")
    checked_count(e.get("point_draws", 1), "eval.point_draws")


def check_loop_length(sequence: str, num_frames: int, min_gap: int) -> None:
    """ConfigError when `eval.min_gap` leaves the loop protocol no query in `sequence` (a
    frame's candidates are at least min_gap frames older): its column would be all zeros."""
    if num_frames <= int(min_gap):
        raise ConfigError(
            f"eval.min_gap={min_gap}: sequence {sequence!r} has {num_frames} frames, so no "
            f"frame has a candidate {min_gap} frames older; expected a min_gap below {num_frames}"
        )
