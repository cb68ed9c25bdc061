"""The whitening power of each "+ whitening" row, chosen on the validation sequences.

One power for every row (eval.whiten_power) is a guess for most of them: on the cross-scene
benchmark's validation towns -0.5 beat -0.25 for most rows and training runs, on the demo's
town 01 -0.25 beat -0.5 (docs/cross_scene.md "Two turns of the cloud", "What make demo does"). With
eval.whiten_power_choices, each row's whitening is fitted at every power listed (and at
eval.whiten_power, which wins ties) on its training descriptors, and the one of best mean
max F1 on the validation sequences is kept: data.val_sequences by the loop protocol and
data.val_splits by the split protocol, the sequences that pick the best checkpoint. The
evaluated sequences are never read for the choice.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from lcpr_jax.data.pipeline import val_splits
from lcpr_jax.errors import ConfigError
from lcpr_jax.evaluation.plan import EvalSet
from lcpr_jax.evaluation.scoring import score_sets
from lcpr_jax.retrieval.whitening import Whitening


def whitening_powers(eval_config) -> tuple[float, ...]:
    """eval.whiten_power, then each other power of eval.whiten_power_choices; ConfigError
    naming the key when one is not a number in [-1, 0)."""
    first = float(eval_config.get("whiten_power", 0.0))
    powers = [first]
    for value in eval_config.get("whiten_power_choices", ()) or ():
        try:
            power = float(value)
        except (TypeError, ValueError):
            power = float("nan")
        if not -1.0 <= power < 0.0:
            raise ConfigError(
                f"eval.whiten_power_choices: {value!r} is not a power in [-1, 0) "
                "(-0.5: full whitening, -0.25: half of it)"
            )
        if power not in powers:
            powers.append(power)
    return tuple(powers)


def validation_sets(data_config) -> list[tuple[str, EvalSet]]:
    """[(protocol, EvalSet)]: each data.val_sequences sequence by the loop protocol, each
    data.val_splits pair's queries against its database by the split protocol."""
    loops = [("loop", EvalSet(str(s), (str(s),))) for s in data_config.get("val_sequences", ())]
    splits = [("split", EvalSet(f"{db}->{q}", (q,), (db,))) for db, q in val_splits(data_config)]
    return [*loops, *splits]


def sequences_of(sets: list[tuple[str, EvalSet]]) -> list[str]:
    """Every sequence `sets` read, each once, in order."""
    names = [n for _, s in sets for n in (*s.database, *s.queries)]
    return list(dict.fromkeys(names))


def mean_max_f1(descs: dict, caches: dict, sets: list[tuple[str, EvalSet]], e) -> float:
    """Mean max F1 over `sets` of per-sequence descriptors `descs[sequence]`."""
    values = [score_sets(descs, caches, [s], protocol, e)[s.name].max_f1 for protocol, s in sets]
    return float(np.mean(values))


def choose_power(fits: dict[float, Whitening], descs: dict, caches: dict, sets, e) -> Whitening:
    """The whitening of `fits` ({power: Whitening} in the order tried) whose whitened
    `descs` (validation descriptors per sequence) score the best mean max F1 over `sets`;
    the first tried on a tie. It carries every power's score (Whitening.validation)."""
    scores = {
        power: mean_max_f1({n: white(d) for n, d in descs.items()}, caches, sets, e)
        for power, white in fits.items()
    }
    best = max(scores, key=lambda power: scores[power])  # max keeps the first of a tie
    return dataclasses.replace(fits[best], validation=tuple(scores.items()))
