"""Protocol metrics against direct, slow NumPy loops and scikit-learn."""

from pathlib import Path

import numpy as np
import pytest

from lcpr_jax.retrieval import metrics, search

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"


def _route(n, rng):
    """A 2-D route that drives a loop and then repeats its first part with noise."""
    t = np.linspace(0, 2 * np.pi, n // 2, endpoint=False)
    loop = np.stack([40 * np.cos(t), 40 * np.sin(t), np.zeros_like(t)], axis=1)
    again = loop[: n - len(loop)] + rng.normal(0, 1.5, (n - len(loop), 3)) * [1, 1, 0]
    return np.concatenate([loop, again])


def _slow_loop(desc, pos, d_pos, min_gap):
    """Direct definition of the loop protocol: one query at a time."""
    rows = []
    for i in range(len(desc)):
        db = np.arange(0, i - min_gap + 1)
        if len(db) == 0:
            continue
        dd = np.linalg.norm(desc[db] - desc[i], axis=1)
        gd = np.linalg.norm(pos[db] - pos[i], axis=1)
        order = np.argsort(dd, kind="stable")
        rows.append((dd[order[0]], gd[order[0]] <= d_pos, (gd <= d_pos).any(), gd[order] <= d_pos))
    return rows


def _slow_pr(rows):
    thresholds = np.unique([r[0] for r in rows])
    prec, rec = [], []
    for t in thresholds:
        tp = sum(1 for d, c, _, _ in rows if d <= t and c)
        fp = sum(1 for d, c, _, _ in rows if d <= t and not c)
        fn = sum(1 for d, _, p, _ in rows if d > t and p)
        prec.append(tp / (tp + fp))
        rec.append(tp / (tp + fn) if tp + fn else 0.0)
    return thresholds, np.array(prec), np.array(rec)


@pytest.mark.parametrize("min_gap", [1, 20])
def test_loop_closure_pr_matches_slow_loop(min_gap):
    rng = np.random.default_rng(0)
    pos = _route(240, rng)
    # Descriptors: a noisy function of position, so revisits are found only sometimes.
    desc = np.concatenate([pos[:, :2] / 40, rng.normal(0, 0.3, (len(pos), 6))], axis=1)
    desc /= np.linalg.norm(desc, axis=1, keepdims=True)
    res = metrics.loop_closure_pr(desc, pos, d_pos=5.0, min_gap=min_gap)
    rows = _slow_loop(desc, pos, 5.0, min_gap)
    thresholds, prec, rec = _slow_pr(rows)
    np.testing.assert_allclose(res.thresholds, thresholds, rtol=1e-9)
    np.testing.assert_allclose(res.precision, prec)
    np.testing.assert_allclose(res.recall, rec)
    f1 = np.where(prec + rec > 0, 2 * prec * rec / np.maximum(prec + rec, 1e-12), 0)
    assert res.max_f1 == pytest.approx(f1.max())
    clean = [
        r for r, t in zip(rec, thresholds, strict=True) if all(c or d > t for d, c, _, _ in rows)
    ]
    clean = [r for r in clean if r > 0]
    assert res.recall_at_100_precision == pytest.approx(max(clean) if clean else 0.0)
    revisit_rows = [r for r in rows if r[2]]
    assert res.num_queries == len(rows) and res.num_revisits == len(revisit_rows) > 0
    for k in (1, 5, 10):
        want = np.mean([r[3][:k].any() for r in revisit_rows])
        assert res.recall_at[str(k)] == pytest.approx(want)
    n_db = [len(r[3]) for r in revisit_rows]
    want = np.mean(
        [r[3][: max(1, round(m / 100))].any() for r, m in zip(revisit_rows, n_db, strict=True)]
    )
    assert res.recall_at["1%"] == pytest.approx(want)


def test_pr_curve_matches_sklearn_when_definitions_coincide():
    sk = pytest.importorskip("sklearn.metrics", reason="scikit-learn (test extra) not installed")
    rng = np.random.default_rng(1)
    dist = rng.uniform(0, 1, 300)
    correct = rng.uniform(size=300) < 1 - dist  # closer matches are more often right
    # With has_positive == correct, recall TP/(TP+FN) is sklearn's TP/P.
    precision, recall, thresholds, _, _ = metrics.pr_curve(dist, correct, correct)
    sp, sr, st = sk.precision_recall_curve(correct, -dist)
    # sklearn orders by ascending score (descending distance) and appends (1, 0).
    np.testing.assert_allclose(-st[::-1], thresholds)
    np.testing.assert_allclose(sp[:-1][::-1], precision)
    np.testing.assert_allclose(sr[:-1][::-1], recall)


def test_split_pr_matches_direct_search():
    rng = np.random.default_rng(2)
    db_pos = rng.uniform(0, 100, (150, 2))
    q_pos = np.concatenate(
        [db_pos[:60] + rng.normal(0, 1, (60, 2)), rng.uniform(200, 300, (20, 2))]
    )
    db = np.concatenate([db_pos / 100, rng.normal(0, 0.05, (150, 4))], axis=1)
    q = np.concatenate([q_pos / 100, rng.normal(0, 0.05, (80, 4))], axis=1)
    res = metrics.split_pr(db, db_pos, q, q_pos, d_pos=3.0)
    top1 = np.linalg.norm(q[:, None] - db[None], axis=2).argmin(axis=1)
    gdist = np.linalg.norm(q_pos[:, None] - db_pos[None], axis=2)
    correct = gdist[np.arange(80), top1] <= 3.0
    assert res.num_queries == 80 and res.num_revisits == int((gdist <= 3.0).any(axis=1).sum())
    assert res.recall_at["1"] == pytest.approx(correct.sum() / res.num_revisits)
    assert 0 < res.max_f1 <= 1 and res.recall_at["10"] >= res.recall_at["5"] >= res.recall_at["1"]
    d = res.to_dict()
    assert set(d) >= {"max_f1", "recall_at_100_precision", "recall_at", "num_queries"}
    at = res.thresholds == d["threshold_at_max_f1"]
    p, r = res.precision[at][0], res.recall[at][0]
    assert 2 * p * r / (p + r) == pytest.approx(res.max_f1)


def test_precomputed_neighbours_give_same_result():
    rng = np.random.default_rng(3)
    pos = _route(200, rng)
    desc = rng.normal(size=(200, 8))
    direct = metrics.loop_closure_pr(desc, pos, min_gap=30)
    nb = search.loop_top_k(desc, 12, 30)
    again = metrics.loop_closure_pr(None, pos, min_gap=30, neighbours=nb)
    np.testing.assert_array_equal(direct.precision, again.precision)
    assert direct.to_dict() == again.to_dict()


def test_perfect_descriptors_reach_full_precision():
    rng = np.random.default_rng(4)
    pos = _route(200, rng)
    res = metrics.loop_closure_pr(pos, pos, d_pos=5.0, min_gap=30)  # descriptor = position
    assert res.recall_at_100_precision > 0.5 and res.recall_at["1"] == 1.0


def test_faiss_backend_same_as_numpy():
    pytest.importorskip("faiss", reason="the optional faiss extra is not installed")
    rng = np.random.default_rng(5)
    db, q = rng.normal(size=(500, 16)), rng.normal(size=(40, 16))
    a, b = search.top_k(db, q, 5, "numpy"), search.top_k(db, q, 5, "faiss")
    np.testing.assert_array_equal(a.indices, b.indices)
    np.testing.assert_allclose(a.distances, b.distances, rtol=1e-4)


def _kitti_positions(seq):
    file = SHARED / "kitti" / "poses" / f"{seq}.txt"
    if not file.is_file():
        pytest.skip("KITTI poses: ../shared/data (real sample files) is not beside this checkout")
    return np.loadtxt(file)[:, [3, 7, 11]]


def test_loop_revisits_on_real_kitti_poses():
    counts = {
        s: int(metrics.loop_revisits(_kitti_positions(s)).sum())
        for s in ("00", "01", "02", "03", "04", "05", "06", "08")
    }
    for s in ("01", "03", "04"):
        assert counts[s] == 0, counts
    for s in ("00", "02", "05", "06", "08"):
        assert 100 <= counts[s] <= 3000, counts


def test_loop_revisits_matches_slow_definition():
    rng = np.random.default_rng(6)
    pos = _route(150, rng)
    want = [any(np.linalg.norm(pos[j] - pos[i]) <= 5 for j in range(i - 19)) for i in range(150)]
    np.testing.assert_array_equal(metrics.loop_revisits(pos, 5.0, 20), want)


@pytest.mark.parametrize("n", [0, 10, 51])
def test_short_sequences_and_empty_databases(n):
    rng = np.random.default_rng(7)
    far = rng.normal(size=(n, 3)) * 1e4  # no two frames within d_pos
    res = metrics.loop_closure_pr(rng.normal(size=(n, 4)), far, min_gap=50)
    assert res.num_queries == max(0, n - 50) and res.max_f1 == 0.0
    empty = metrics.split_pr(
        np.zeros((0, 4)), np.zeros((0, 3)), rng.normal(size=(3, 4)), np.zeros((3, 3))
    )
    assert empty.num_queries == 0 and empty.recall_at["1"] == 0.0


def test_no_revisits_gives_zero_recall_and_f1():
    rng = np.random.default_rng(8)
    pos = np.c_[np.arange(100) * 10.0, np.zeros((100, 2))]  # a straight road, never revisited
    res = metrics.loop_closure_pr(rng.normal(size=(100, 4)), pos, min_gap=5)
    assert res.num_revisits == 0 and res.max_f1 == 0.0 and (res.precision == 0).all()
