"""Hard-negative mining on a fake embedding: far, nearest by descriptor, deterministic, resumed."""

import numpy as np
import pytest

from lcpr_jax.data.mining import MinedTuples, check_mining, mine_hard
from lcpr_jax.data.tuples import TupleBatches
from lcpr_jax.errors import ConfigError, DataError
from tests.data.test_tuples import data_config, make_cache, two_pass_route


def _fake_embedding(n, dim=4, seed=0):
    return np.random.default_rng(seed).normal(size=(n, dim)).astype(np.float32)


@pytest.fixture
def two_towns(tmp_path):
    pos, t = two_pass_route()
    return [make_cache(tmp_path / "00", pos, t, seed=0), make_cache(tmp_path / "01", pos, t, 1)]


def test_mined_negatives_are_far_and_the_nearest_by_descriptor(two_towns):
    d = data_config()
    batches = TupleBatches(two_towns, d, 4, seed=0)
    index = batches.index
    desc = _fake_embedding(len(index.positions))
    mined = mine_hard(index, desc, pool_size=5)
    assert mined.negatives.shape == (len(index.queries), 5)
    for k, q in enumerate(index.queries):
        pool = mined.negatives[k]
        assert (pool >= 0).all()
        far = index.negatives(k)  # brute force: every frame of q's town beyond d_neg
        assert np.isin(pool, far).all()
        assert (np.linalg.norm(index.positions[pool] - index.positions[q], axis=1) > 30.0).all()
        # the 5 nearest of them in descriptor space, nearest first
        dist = np.linalg.norm(desc[far] - desc[q], axis=1)
        np.testing.assert_array_equal(pool, far[np.argsort(dist, kind="stable")[:5]])
        # Towns without a shared world frame are mined apart.
        assert (pool >= index.group_start[k]).all() and (pool < index.group_stop[k]).all()
    again = mine_hard(index, desc.copy(), pool_size=5, chunk=7)  # chunking does not matter
    np.testing.assert_array_equal(mined.negatives, again.negatives)


def test_pool_padding_and_hard_positives(two_towns):
    batches = TupleBatches(two_towns[:1], data_config(), 4, seed=0)
    index = batches.index
    desc = _fake_embedding(len(index.positions), seed=3)
    mined = mine_hard(index, desc, pool_size=60, hard_positives=True)
    for k, q in enumerate(index.queries):
        # fewer than 60 far frames: the pool is the far frames, padded with -1
        assert (mined.negatives[k] >= 0).sum() == len(index.negatives(k))
        pos = index.positives[k]
        want = pos[np.argmax(np.linalg.norm(desc[pos] - desc[q], axis=1))]
        assert mined.positives[k] == want
    with pytest.raises(DataError, match="one row per training frame"):
        mine_hard(index, desc[:-1], pool_size=3)


def test_batches_draw_from_the_pool_and_resume_with_it(two_towns):
    d = data_config(random_negative_fraction=0.0, prefetch=2)
    batches = TupleBatches(two_towns, d, 4, seed=2)
    index = batches.index
    mined = mine_hard(index, _fake_embedding(len(index.positions), seed=1), 3, hard_positives=True)
    batches.set_mined(mined)
    row_of = {int(q): k for k, q in enumerate(index.queries)}
    for b in range(len(batches)):
        ids, _ = batches.tuple_ids(0, b)
        for row in ids:
            k = row_of[int(row[0])]
            assert row[1] == mined.positives[k]
            assert np.isin(row[2:], mined.negatives[k]).all() and len(set(row[2:])) == 2
    # Some random negatives mixed in: not all of them are from the pool any more.
    mixed = TupleBatches(two_towns, data_config(random_negative_fraction=0.5), 4, seed=2)
    mixed.set_mined(mined)
    ids = np.concatenate([mixed.tuple_ids(0, b)[0] for b in range(len(mixed))])
    in_pool = [np.isin(r[2:], mined.negatives[row_of[int(r[0])]]) for r in ids]
    assert 0.2 < np.mean(in_pool) < 0.95
    assert all(len(set(r[2:])) == 2 for r in ids)
    # The pool travels with the iterator state: a restored iterator makes the same batches.
    it = batches.iterate_epoch()
    [next(it) for _ in range(3)]
    it.close()
    state = batches.state()
    assert state["batch"] == 3 and "mined" in state
    restored = TupleBatches(two_towns, d, 4, seed=2)
    restored.restore(state)
    np.testing.assert_array_equal(restored.mined.negatives, mined.negatives)
    for x, y in zip(list(batches), list(restored), strict=True):
        np.testing.assert_array_equal(x["points"], y["points"])
        np.testing.assert_array_equal(x["positions"], y["positions"])


def test_batches_carry_positions_and_groups(two_towns):
    batches = TupleBatches(two_towns, data_config(), 4, seed=0)
    batch = batches.make_batch(0, 0)
    ids, _ = batches.tuple_ids(0, 0)
    want = batches.index.positions[ids] - batches.index.positions[0]
    np.testing.assert_allclose(batch["positions"], want, atol=1e-5)
    np.testing.assert_array_equal(batch["groups"], (ids >= len(two_towns[0])).astype(np.int32))
    shared = TupleBatches(two_towns, data_config(shared_world_frame=True), 4, seed=0)
    assert (shared.make_batch(0, 0)["groups"] == 0).all()


def test_mining_settings_are_checked(two_towns):
    assert check_mining(data_config(mining="hard")) == "hard"
    with pytest.raises(ConfigError, match="data.mining='hardest'"):
        check_mining(data_config(mining="hardest"))
    with pytest.raises(ConfigError, match="data.hard_negative_pool=0"):
        check_mining(data_config(mining="hard", hard_negative_pool=0))
    with pytest.raises(ConfigError, match="random_negative_fraction=1.5"):
        check_mining(data_config(random_negative_fraction=1.5))
    batches = TupleBatches(two_towns, data_config(), 4, seed=0)
    with pytest.raises(DataError, match="mined tuples for 3 queries"):
        batches.set_mined(MinedTuples(np.zeros((3, 2), np.int64)))
