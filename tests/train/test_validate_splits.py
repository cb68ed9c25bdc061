"""Validation over loop sequences and (database, queries) split pairs (data.val_splits)."""

from types import SimpleNamespace

import numpy as np
import pytest

import lcpr_jax.embed
from lcpr_jax.data.pipeline import val_splits
from lcpr_jax.errors import ConfigError
from lcpr_jax.train.loop import validate
from tests.train.tiny_data import tiny_config


def _seq(positions, scramble=False):
    pos = np.asarray(positions, np.float64)
    desc = pos[:, :2].copy()
    if scramble:  # descriptors that say nothing about the place
        desc = np.random.default_rng(0).normal(size=desc.shape)
    return SimpleNamespace(positions=pos, desc=desc.astype(np.float32))


def test_split_pairs_are_scored_by_the_split_protocol_and_averaged(monkeypatch):
    monkeypatch.setattr(
        lcpr_jax.embed, "embed_sequence", lambda model, variables, cache, *a, **k: cache.desc
    )
    config = tiny_config()
    config.eval.min_gap = 5
    x = np.arange(40, dtype=np.float64) * 3.0
    db = _seq(np.stack([x, 0 * x, 0 * x], 1))
    good = _seq(np.stack([x + 0.5, 0 * x + 1, 0 * x], 1))  # descriptors = positions: perfect
    bad = _seq(np.stack([x + 0.5, 0 * x + 1, 0 * x], 1), scramble=True)
    perfect = validate(None, None, [(db, good)], config, forward=lambda *a: None)
    assert perfect["val_max_f1"] == pytest.approx(1.0)
    scrambled = validate(None, None, [(db, bad)], config, forward=lambda *a: None)
    assert scrambled["val_max_f1"] < 0.5
    both = validate(None, None, [(db, good), (db, bad)], config, forward=lambda *a: None)
    assert both["val_max_f1"] == pytest.approx((1.0 + scrambled["val_max_f1"]) / 2)
    # A loop sequence beside a pair: a route driven twice, descriptors = positions.
    loop = _seq(np.concatenate([db.positions, good.positions]))
    mixed = validate(None, None, [loop, (db, good)], config, forward=lambda *a: None)
    assert mixed["val_max_f1"] == pytest.approx(1.0)


def test_val_splits_are_checked():
    config = tiny_config()
    config.data.val_splits = (("10", "11"),)
    assert val_splits(config.data) == [("10", "11")]
    config.data.val_splits = (("10",),)
    with pytest.raises(ConfigError, match="data.val_splits entry"):
        val_splits(config.data)
