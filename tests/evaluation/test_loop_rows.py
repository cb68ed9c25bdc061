"""evaluate's "+ verification" and "+ sequence" rows on a small route with known poses."""

from types import SimpleNamespace

import numpy as np

from configs.default import get_config
from lcpr_jax.data import verify_cache
from lcpr_jax.evaluation import report
from lcpr_jax.evaluation.loop_rows import add_rows
from lcpr_jax.evaluation.run import EvalSet
from tests.evaluation.test_loops import _route


def test_rows_scores_pose_errors_and_table(monkeypatch):
    clouds, scans, descs, _ = _route()
    positions = np.array([[0.0, 0, 0], [100, 0, 0], [200, 0, 0], [300, 0, 0]] * 2)
    positions[4:, 1] += 1.0
    rng = np.random.default_rng(0)
    points = np.stack([c[rng.choice(len(c), 4000, replace=False)] for c in clouds])
    caches = {"00": SimpleNamespace(positions=positions, points=points)}
    monkeypatch.setattr(verify_cache, "open_verify_scans", lambda *a, **k: {"00": scans})
    config = get_config()
    config.eval.min_gap = 3
    config.eval.sequence_length = 2
    scores = {}
    add_rows(
        scores,
        config,
        caches,
        [EvalSet("00", ("00",))],
        "loop",
        {"00": descs},
        "LCPR",
        scan_context=True,
        progress=False,
    )
    assert list(scores) == [
        "LCPR + verification",
        "Scan Context + verification",
        "LCPR + sequence",
        "Scan Context + sequence",
    ]
    verified = scores["LCPR + verification"]["00"]
    # Frame 7's descriptor points at the wrong street; verification of the top 3 finds it.
    assert verified.recall_at["1"] == 1.0 and verified.recall_at_100_precision == 1.0
    assert verified.pose_error["num_loops"] == 4
    assert verified.pose_error["translation_m"]["p95"] < 0.1
    assert set(verified.verify_ms) == {"registration", "reading", "preparing", "cpu"}
    results = {
        "protocol": "loop",
        "sequences": ["00"],
        "methods": {k: {"00": v["00"].to_dict()} for k, v in scores.items()},
    }
    table = report.markdown_table(results)
    assert "| LCPR + verification | 00 | 4 |" in table
    assert "| LCPR + sequence |" in table
