"""Tuple mining and TupleBatches: the rule, shapes, determinism, resume, the prefetch thread."""

import subprocess
import sys
import threading

import numpy as np
import pytest

from lcpr_jax.data.cache import write_sequence_cache
from lcpr_jax.data.preprocess import model_inputs
from lcpr_jax.data.tuples import TupleBatches, mine_tuples, sequence_world_groups
from lcpr_jax.errors import DataError
from tests.conftest import REPO_ROOT
from tests.data.fixtures import get_config

H, W, P = 6, 8, 16


def two_pass_route(n_pass=30, step=3.0, revisit_t0=200.0):
    """A straight road driven twice (t 0..29 s, then 200..229 s): positions [2n, 3], times."""
    x = np.arange(n_pass) * step
    pos = np.concatenate([np.stack([x, 0 * x, 0 * x], 1), np.stack([x + 0.5, 1 + 0 * x, 0 * x], 1)])
    times = np.concatenate([np.arange(n_pass, dtype=float), revisit_t0 + np.arange(n_pass)])
    return pos, times


def make_cache(path, positions, timestamps, seed=0):
    rng = np.random.default_rng(seed)
    n = len(positions)
    images = rng.integers(0, 256, (n, H, W, 3), dtype=np.uint8)
    points = rng.uniform(-20, 20, (n, P, 3)).astype(np.float32)
    return write_sequence_cache(
        path, images, points, positions, timestamps, {"sequence": path.name}
    )


def data_config(**overrides):
    d = get_config("tiny").data
    d.d_pos, d.d_neg, d.time_exclusion_s, d.num_negatives, d.prefetch = 5.0, 30.0, 10.0, 2, 2
    d.augment = False
    d.update(overrides)
    return d


def test_positives_are_revisits_and_negatives_far():
    pos, t = two_pass_route()
    index = mine_tuples([pos], [t], 5.0, 30.0, 10.0, 2)
    assert len(index.queries) == 60
    for k, (q, positives) in enumerate(zip(index.queries, index.positives, strict=True)):
        d = np.linalg.norm(pos[positives] - pos[q], axis=1)
        assert len(positives) and (d <= 5.0).all() and q not in positives
        # Frames 3 m ahead on the same pass are closer in time than 10 s: not positives.
        assert (np.abs(t[positives] - t[q]) >= 10.0).all()
        far = np.flatnonzero(np.linalg.norm(pos - pos[q], axis=1) > 30)
        np.testing.assert_array_equal(index.negatives(k), far)
        assert index.num_far[k] == len(far)
        drawn = index.sample_negatives(np.random.default_rng(k), k, 5)
        assert len(set(drawn)) == 5 and np.isin(drawn, far).all()


def test_single_pass_falls_back_to_neighbours():
    pos, t = two_pass_route()
    pos, t = pos[:30], t[:30]
    index = mine_tuples([pos], [t], 5.0, 30.0, 10.0, 2)
    assert len(index.queries) == 30
    assert all(
        np.abs(t[p] - t[q]).max() < 10 for q, p in zip(index.queries, index.positives, strict=True)
    )
    strict = mine_tuples([pos], [t], 5.0, 30.0, 10.0, 2, neighbour_positives=False)
    assert len(strict.queries) == 0


def test_sequences_are_mined_apart_unless_sharing_a_frame():
    pos, t = two_pass_route()
    a, b = (pos[:30], t[:30]), (pos[30:], t[30:])
    apart = mine_tuples([a[0], b[0]], [a[1], b[1]], 5.0, 30.0, 10.0, 2, neighbour_positives=False)
    assert len(apart.queries) == 0
    shared = mine_tuples(
        [a[0], b[0]],
        [a[1], b[1]],
        5.0,
        30.0,
        10.0,
        2,
        neighbour_positives=False,
        shared_world_frame=True,
    )
    assert len(shared.queries) == 60
    assert all(
        ((p >= 30) != (q >= 30)).all()
        for q, p in zip(shared.queries, shared.positives, strict=True)
    )


def test_frame_groups_share_a_frame_for_listed_sequences_only(tmp_path):
    """Two passes of one town listed in data.frame_groups are mined across; a third sequence
    at the same coordinates (another town) stays apart."""
    pos, t = two_pass_route()
    seqs = [("03", pos[:30], t[:30]), ("04", pos[30:], t[30:]), ("05", pos[:30], t[:30])]
    caches = [make_cache(tmp_path / n, p, tt, seed=k) for k, (n, p, tt) in enumerate(seqs)]
    d = data_config(frame_groups=(("03", "04"),), neighbour_positives=False)
    tb = TupleBatches(caches, d, batch_size=4, seed=0)
    assert sequence_world_groups(["03", "04", "05"], d) == [0, 0, 2]
    np.testing.assert_array_equal(np.unique(tb.frame_groups), [0, 2])
    # Only the two grouped passes have revisits (each other); sequence 05 has none.
    assert len(tb.index.queries) == 60 and tb.index.queries.max() < 60
    for q, p in zip(tb.index.queries, tb.index.positives, strict=True):
        assert ((p >= 30) != (q >= 30)).all() and (p < 60).all()
    with pytest.raises(DataError, match="not consecutive"):
        sequence_world_groups(["03", "05", "04"], d)
    assert sequence_world_groups(["03", "04"], data_config(shared_world_frame=True)) == [0, 0]


@pytest.fixture
def caches(tmp_path):
    pos, t = two_pass_route()
    return [make_cache(tmp_path / "00", pos, t)]


# 1 negative: the paper's (query, positive, negative) triplets (the `paper` size).
@pytest.mark.parametrize("num_negatives", [2, 1])
def test_batches_shapes_order_and_values(caches, num_negatives):
    d = data_config(num_negatives=num_negatives)
    tb = TupleBatches(caches, d, batch_size=4, seed=0)
    assert len(tb) == 60 // 4
    batch = next(iter(tb))
    t = 2 + num_negatives
    assert batch["images"].shape == (4, t, H, W, 3) and batch["images"].dtype == np.float32
    assert batch["points"].shape == (4, t, P, 3) and batch["points"].dtype == np.float32
    ids, _ = tb.tuple_ids(0, 0)
    pos = caches[0].positions
    d_qp = np.linalg.norm(pos[ids[:, 1]] - pos[ids[:, 0]], axis=1)
    d_qn = np.linalg.norm(pos[ids[:, 2:]] - pos[ids[:, :1]], axis=2)
    assert (d_qp <= 5.0).all() and (d_qn > 30.0).all()
    assert all(len(set(row[2:])) == num_negatives for row in ids)
    images, points = model_inputs(caches[0].images[ids], caches[0].points[ids], d.point_scale)
    np.testing.assert_array_equal(batch["images"], images)
    np.testing.assert_array_equal(batch["points"], points)


def _take(tb, k):
    out = []
    for batch in tb.iterate_epoch():
        out.append(batch)
        if len(out) == k:
            break
    return out


def test_deterministic_for_a_seed(caches):
    a = _take(TupleBatches(caches, data_config(augment=True), 4, seed=3), 3)
    b = _take(TupleBatches(caches, data_config(augment=True), 4, seed=3), 3)
    c = _take(TupleBatches(caches, data_config(augment=True), 4, seed=4), 3)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x["points"], y["points"])
        np.testing.assert_array_equal(x["images"], y["images"])
    assert not np.array_equal(a[0]["points"], c[0]["points"])


@pytest.mark.parametrize("prefetch", [0, 2])
def test_restore_resumes_mid_epoch(caches, prefetch):
    d = data_config(augment=True, prefetch=prefetch)
    original = TupleBatches(caches, d, 4, seed=1)
    list(original)  # a whole epoch, then part of the next
    _take(original, 5)
    state = original.state()
    assert state["epoch"] == 1 and state["batch"] == 5
    restored = TupleBatches(caches, d, 4, seed=1)
    restored.restore(state)
    rest_a, rest_b = list(original), list(restored)
    assert len(rest_a) == len(original) - 5 == len(rest_b)
    for x, y in zip(rest_a, rest_b, strict=True):
        np.testing.assert_array_equal(x["points"], y["points"])
        np.testing.assert_array_equal(x["images"], y["images"])
    assert original.state()["epoch"] == restored.state()["epoch"] == 2


def test_augmentation(caches):
    plain = next(iter(TupleBatches(caches, data_config(), 4, seed=0)))
    d = data_config(augment=True, augment_translation_m=0.0, augment_color_jitter=0.0)
    yawed = next(iter(TupleBatches(caches, d, 4, seed=0)))
    assert not np.allclose(yawed["points"], plain["points"])
    # A yaw about z keeps each point's distance from the z axis and its height.
    np.testing.assert_allclose(
        np.linalg.norm(yawed["points"][..., :2], axis=-1),
        np.linalg.norm(plain["points"][..., :2], axis=-1),
        rtol=1e-5,
    )
    np.testing.assert_allclose(yawed["points"][..., 2], plain["points"][..., 2], rtol=1e-6)
    np.testing.assert_allclose(yawed["images"], plain["images"], atol=1e-5)
    jittered = next(iter(TupleBatches(caches, data_config(augment=True), 4, seed=0)))
    assert not np.allclose(jittered["images"], plain["images"])


def _prefetch_threads():
    return [t for t in threading.enumerate() if t.name == "tuple-prefetch" and t.is_alive()]


def test_prefetch_error_reaches_consumer_and_thread_stops(caches, monkeypatch):
    tb = TupleBatches(caches, data_config(prefetch=2), 4, seed=0)
    make = tb.make_batch

    def failing(epoch, batch):
        if batch == 2:
            raise OSError("disk gone")
        return make(epoch, batch)

    monkeypatch.setattr(tb, "make_batch", failing)
    got = []
    with pytest.raises(OSError, match="disk gone"):
        for batch in tb:
            got.append(batch)
    assert len(got) == 2 and tb.state()["batch"] == 2
    assert not _prefetch_threads()


def test_abandoned_epoch_stops_the_thread(caches):
    tb = TupleBatches(caches, data_config(prefetch=1), 4, seed=0)
    it = tb.iterate_epoch()
    next(it)
    it.close()
    assert not _prefetch_threads() and tb.state()["batch"] == 1


def test_too_few_tuples(caches):
    with pytest.raises(DataError, match="expected at least batch size 100"):
        TupleBatches(caches, data_config(), batch_size=100, seed=0)


def test_no_hang_at_exit_with_an_unfinished_epoch(tmp_path):
    pos, t = two_pass_route()
    make_cache(tmp_path / "00", pos, t)
    script = f"""
from lcpr_jax.data.cache import SequenceCache
from lcpr_jax.data.tuples import TupleBatches
from tests.data.test_tuples import data_config
tb = TupleBatches([SequenceCache.open({str(tmp_path / "00")!r})], data_config(prefetch=3), 4, 0)
it = iter(tb)
next(it)
print("left", tb.state()["batch"])
"""
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60, cwd=REPO_ROOT
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "left 1"


def test_negative_sampling_both_paths_uniform():
    # 200 frames 5 m apart: most of the road is beyond 30 m (rejection sampling), except
    # for a short road (explicit list); both must draw only negatives, all of them over time.
    for n in (200, 14):
        x = np.arange(n) * 5.0
        pos = np.stack([x, 0 * x, 0 * x], 1)
        index = mine_tuples([pos], [np.arange(n) * 100.0], 5.0, 30.0, 10.0, 2)
        k = int(np.flatnonzero(index.queries == (n // 2 if n > 100 else 0))[0])
        rng = np.random.default_rng(0)
        drawn = np.concatenate([index.sample_negatives(rng, k, 3) for _ in range(1000)])
        far = index.negatives(k)
        assert np.isin(drawn, far).all()
        assert set(drawn.tolist()) == set(far.tolist())
