"""The whitening power of each "+ whitening" row chosen on the validation sequences
(eval.whiten_power_choices, evaluation/whitening_choice.py)."""

import jax
import numpy as np
import pytest

from configs.default import get_config
from lcpr_jax.errors import ConfigError
from lcpr_jax.evaluation.plan import EvalSet
from lcpr_jax.evaluation.run import evaluate
from lcpr_jax.evaluation.whitening_choice import (
    choose_power,
    mean_max_f1,
    validation_sets,
    whitening_powers,
)
from lcpr_jax.retrieval.metrics import loop_closure_pr
from lcpr_jax.retrieval.whitening import Whitening, fit_whitening, load_whitening
from tests.evaluation.test_run import _init_frame, _save_best, _tiny_cache
from tests.evaluation.toy import ToyNet


def test_the_powers_tried_start_with_whiten_power_and_bad_ones_are_named():
    e = get_config("").eval
    assert whitening_powers(e) == (-0.25, -0.5)  # the default: -0.25 wins a tie
    e.whiten_power_choices = (-0.5, -0.25, -0.5)
    assert whitening_powers(e) == (-0.25, -0.5)
    e.whiten_power_choices = ()
    assert whitening_powers(e) == (-0.25,)
    for bad in (0.0, -2.0, "half"):
        e.whiten_power_choices = (bad,)
        with pytest.raises(ConfigError, match="eval.whiten_power_choices"):
            whitening_powers(e)


def test_validation_sets_are_the_loop_sequences_then_the_split_pairs():
    d = get_config("").data
    d.val_sequences = ("07", "08")
    d.val_splits = (("10", "11"),)
    assert validation_sets(d) == [
        ("loop", EvalSet("07", ("07",))),
        ("loop", EvalSet("08", ("08",))),
        ("split", EvalSet("10->11", ("11",), ("10",))),
    ]


class _Cache:
    def __init__(self, positions):
        self.positions = positions


def _route(n=40, dim=6, seed=0):
    """A route driven twice: descriptors a noisy function of the place, in a random basis."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) % (n // 2)
    positions = np.stack([10.0 * t, np.zeros(n), np.zeros(n)], axis=1)
    places = rng.normal(size=(n // 2, dim))
    return places[t] + rng.normal(0, 0.05, (n, dim)), {"r": _Cache(positions)}


def test_the_power_of_best_validation_max_f1_is_kept_and_a_tie_keeps_the_first():
    descs, caches = _route()
    e = get_config("").eval
    e.min_gap = 5
    sets = [("loop", EvalSet("r", ("r",)))]
    dim = descs.shape[1]
    keeps = Whitening(np.zeros(dim), np.eye(dim), -0.25, 40)
    # One direction only: every descriptor becomes +-1, the places are lost.
    loses = Whitening(np.zeros(dim), np.eye(dim)[:, :1], -0.5, 40)
    assert mean_max_f1({"r": keeps(descs)}, caches, sets, e) > mean_max_f1(
        {"r": loses(descs)}, caches, sets, e
    )
    chosen = choose_power({-0.5: loses, -0.25: keeps}, {"r": descs}, caches, sets, e)
    assert chosen.power == -0.25 and np.array_equal(chosen.projection, keeps.projection)
    assert [p for p, _ in chosen.validation] == [-0.5, -0.25]
    same = Whitening(np.zeros(dim), np.eye(dim), -0.5, 40)
    tie = choose_power({-0.25: keeps, -0.5: same}, {"r": descs}, caches, sets, e)
    assert tie.power == -0.25


def test_evaluate_chooses_each_rows_power_on_the_validation_sequence(tmp_path):
    from lcpr_jax.embed import embed_sequence
    from lcpr_jax.runs.checkpoints import load_variables

    config = get_config("tiny")
    config.eval.min_gap = 8
    config.eval.whiten_power = -0.25
    config.eval.whiten_power_choices = (-0.5,)
    config.data.train_sequences = ("00",)
    config.data.val_sequences = ("02",)
    caches = {name: _tiny_cache(tmp_path / name, config) for name in ("00", "01", "02")}
    model = ToyNet()
    workdir = tmp_path / "run"
    _save_best(workdir, config, model.init(jax.random.key(1), *_init_frame(config)))
    results = evaluate(
        config, workdir, "best", caches=caches, scan_context=False, progress=False, model=model
    )
    powers = results["whitening_powers"]
    assert set(powers) == {"LCPR + whitening", *(f"{b} + whitening" for b in _branch_rows())}

    # The recorded scores are the validation sequence's, whitened by fits on "00".
    variables = load_variables(workdir, "best")[1]
    embed = lambda name: embed_sequence(model, variables, caches[name], config.data, 16, False)
    train, val = embed("00"), embed("02")
    expected = {
        f"{p:g}": loop_closure_pr(
            fit_whitening(train, p)(val), np.asarray(caches["02"].positions), config.eval.d_pos, 8
        ).max_f1
        for p in (-0.25, -0.5)
    }
    record = powers["LCPR + whitening"]
    assert record["validation"] == pytest.approx(expected, abs=1e-4)
    best = max(expected, key=lambda p: expected[p])  # max keeps -0.25 on a tie
    assert record["power"] == float(best)
    # The saved whitening (the loop detector's) is the chosen one, with its record.
    saved = load_whitening(workdir / "eval" / "whitening.npz")
    assert saved.power == record["power"] and len(saved.validation) == 2
    assert "chosen on the validation sequences" in (workdir / "eval" / "results.md").read_text()


def _branch_rows():
    return ("LCPR image branch", "LCPR point branch", "LCPR fusion branch")
