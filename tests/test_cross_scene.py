"""The synthetic cross-scene benchmark: its config, the table merge (fast) and the whole
command at the tiny size (slow: it generates nine sequences and trains)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from lcpr_jax.errors import ConfigError
from lcpr_jax.experiments import benchmark_table as bt
from lcpr_jax.experiments.cross_scene import variant_config
from tests.conftest import REPO_ROOT

CONFIG_FILE = str(REPO_ROOT / "configs" / "cross_scene.py")


def _config(variant=""):
    from configs import cross_scene

    return cross_scene.get_config(variant)


def _metrics(f1, r100=0.0, queries=10):
    return {
        "max_f1": f1,
        "recall_at_100_precision": r100,
        "recall_at": {"1": f1},
        "num_queries": queries,
        "num_revisits": queries // 2,
    }


def _columns():
    return bt.parse_columns(
        (("same", "loop", ("10",)), ("winter", "split", ("13", "14")), ("water", "loop", ("15",)))
    )


def _fake_results():
    loop = {
        "methods": {
            "LCPR": {"10": _metrics(0.9), "15": _metrics(0.5, 0.25)},
            "LCPR image branch": {"10": _metrics(0.6), "15": _metrics(0.7, 0.1)},
            "LCPR (untrained)": {"10": _metrics(0.2), "15": _metrics(0.1)},
            "Scan Context": {"10": _metrics(0.8), "15": _metrics(0.4)},
            "lidar_only": {"10": _metrics(0.85), "15": _metrics(0.3)},
        }
    }
    split = {
        "methods": {
            "LCPR": {"14": _metrics(0.75, queries=20)},
            "LCPR image branch": {"14": _metrics(0.5)},
            "LCPR (untrained)": {"14": _metrics(0.3)},
            "Scan Context": {"14": _metrics(0.6)},
            "lidar_only": {"14": _metrics(0.65)},
        }
    }
    return {"same": loop, "water": loop, "winter": split}


def test_config_trains_on_urban_towns_unseen_at_evaluation():
    config = _config()
    specs = {s[0]: s for s in config.data.synthetic_sequences}
    train = [specs[s] for s in (*config.data.train_sequences, *config.data.val_sequences)]
    evaluated = {s for c in bt.parse_columns(config.benchmark.columns) for s in c.sequences}
    assert all(spec[1].startswith("urban") for spec in train)
    assert {spec[2] for spec in train}.isdisjoint(specs[s][2] for s in evaluated)
    presets = {specs[s][1] for s in evaluated}
    assert {"urban-loop", "urban-reverse", "urban-offset", "waterway"} <= presets
    assert {"seasons-summer", "seasons-winter"} <= presets
    assert specs["13"][2] == specs["14"][2]  # the two seasons are one town


def test_merge_takes_each_column_from_its_group_and_renames_rows():
    bench = bt.merge(_columns(), _fake_results())
    assert bench["columns"] == ["same", "winter", "water"]
    rows = bench["methods"]
    assert list(rows) == ["LCPR", "image branch", "untrained", "Scan Context", "lidar_only"]
    assert rows["LCPR"]["winter"]["max_f1"] == 0.75
    assert rows["LCPR"]["winter"]["num_queries"] == 20
    assert rows["LCPR"]["water"]["recall_at_100_precision"] == 0.25
    assert rows["lidar_only"]["same"]["max_f1"] == 0.85


def test_markdown_has_recall_only_for_recall_columns_and_names_shortfalls():
    bench = bt.merge(_columns(), _fake_results())
    bench["wall_time_s"] = 120.0
    table = bt.markdown(bench, recall_columns=("water",))
    header = next(line for line in table.splitlines() if line.startswith("| Method"))
    assert header == "| Method | same | winter | water | water R@100%P |"
    lcpr = next(line for line in table.splitlines() if line.startswith("| LCPR |"))
    assert lcpr == "| LCPR | **0.900** | **0.750** | 0.500 | **0.250** |"
    # The image branch beats LCPR on the waterway, and the table says so.
    assert bt.shortfalls(bench) == ["water: image branch max F1 0.700 >= LCPR 0.500"]
    assert "not ahead on: water: image branch" in table
    # So does a baseline run that beats it.
    bench["methods"]["overlap_transformer"] = {"same": {**bench["methods"]["LCPR"]["same"],
                                                        "max_f1": 0.95}}  # fmt: skip
    assert bt.shortfalls(bench)[0] == "same: overlap_transformer max F1 0.950 >= LCPR 0.900"
    assert "Wall time: 2.0 min" in table


def test_columns_are_checked():
    with pytest.raises(ConfigError, match="expected 'loop' with one sequence"):
        bt.parse_columns((("seasons", "split", ("13",)),))
    with pytest.raises(ConfigError, match="protocol 'knn'"):
        bt.parse_columns((("x", "knn", ("10",)),))


def test_variant_config_swaps_the_model_and_its_training_recipe():
    config = _config("tiny")
    config.data.root = "/elsewhere"
    other = variant_config(config, CONFIG_FILE, "lidar_only")
    assert tuple(other.model.branches) == ("points",)
    assert other.model.token_dim == config.model.token_dim  # same (tiny) size
    assert other.data.root == "/elsewhere" and other.variant == "lidar_only"
    assert tuple(config.model.branches) == ("image", "points", "fusion")
    # config_flags reports the file with its ":variant" suffix.
    assert variant_config(config, CONFIG_FILE + ":tiny", "concat").model.branches == (
        "image",
        "points",
    )
    assert other.train.branch_loss_weight == 0.0
    late = variant_config(config, CONFIG_FILE, "late_fusion")
    assert late.model.name == "late_fusion" and late.train.branch_loss_weight == 0.5
    assert late.train.batch_size == config.train.batch_size  # the rest of train stays
    assert other.data.range_image.height == 0
    ot = variant_config(config, CONFIG_FILE, "overlap_transformer")
    assert (ot.data.range_image.height, ot.data.range_image.width) == (16, 90)  # tiny size
    assert ot.data.root == "/elsewhere"


@pytest.mark.slow
def test_cross_scene_command_at_tiny_size(tmp_path):
    workdir = tmp_path / "run"
    proc = subprocess.run(
        [
            sys.executable, "-m", "lcpr_jax.experiments.cross_scene", f"--workdir={workdir}",
            f"--config={CONFIG_FILE}:tiny", f"--config.data.root={tmp_path / 'data'}",
            "--config.train.max_steps=2",
        ],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    bench = json.loads((workdir / "benchmark.json").read_text())
    columns = [c[0] for c in _config("tiny").benchmark.columns]
    assert bench["columns"] == columns
    for row in ("LCPR", "image branch", "point branch", "fusion branch", "untrained"):
        assert set(bench["methods"][row]) == set(columns), row
        assert all(math.isfinite(v["max_f1"]) for v in bench["methods"][row].values())
    assert "Scan Context" in bench["methods"]
    assert bench["methods"]["LCPR"]["summer -> winter"]["num_revisits"] > 0
    assert bench["methods"]["LCPR"]["waterway"]["num_revisits"] > 0
    assert (workdir / "benchmark.md").read_text() in proc.stdout
    assert "waterway R@100%P" in bench["table"]


def test_verification_and_sequence_rows_are_not_counted_as_shortfalls():
    bench = bt.merge(_columns(), _fake_results())
    better = {**bench["methods"]["LCPR"]["same"], "max_f1": 0.99}
    bench["methods"]["+ verification"] = {"same": better}
    bench["methods"]["Scan Context + sequence"] = {"same": better}
    assert not any(line.startswith("same:") for line in bt.shortfalls(bench))
    assert "| + verification | **0.990** |" in bt.markdown(bench)
