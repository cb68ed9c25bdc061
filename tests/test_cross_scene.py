"""The synthetic cross-scene benchmark: its config, the table merge (fast) and the whole
command at the tiny size (slow: it generates two towns a column and trains)."""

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
        (
            ("same", "loop", (("10",), ("11",), ("12",))),
            ("winter", "split", (("13", "14"), ("15", "16"), ("17", "18"))),
        )
    )


# Per row: max F1 on the three towns of "same", then of "winter".
ROWS = {
    "LCPR": ((0.9, 0.8, 0.7), (0.75, 0.7, 0.65)),
    "LCPR image branch": ((0.6, 0.5, 0.4), (0.8, 0.7, 0.6)),  # winter: +0.05, std 0.1
    "LCPR (untrained)": ((0.2, 0.2, 0.2), (0.3, 0.3, 0.3)),
    "Scan Context": ((0.99, 0.99, 0.99), (0.6, 0.6, 0.6)),  # same: +0.19 > std 0.1
    "pointnetvlad": ((0.85, 0.8, 0.75), (0.9, 0.9, 0.9)),  # winter: +0.2 > 0.05
}


def _fake_results():
    """evaluate()-like dicts: one for the loop column (all towns), one per split town."""
    loop = {"methods": {}}
    splits = [{"methods": {}} for _ in range(3)]
    for method, (same, winter) in ROWS.items():
        towns = zip(("10", "11", "12"), same, strict=True)
        loop["methods"][method] = {s: _metrics(f) for s, f in towns}
        for k, (q, f) in enumerate(zip(("14", "16", "18"), winter, strict=True)):
            splits[k]["methods"][method] = {q: _metrics(f, queries=20)}
    return {"same": [loop] * 3, "winter": splits}


def test_config_trains_on_mixed_towns_unseen_at_evaluation():
    config = _config()
    specs = {s[0]: s for s in config.data.synthetic_sequences}
    d = config.data
    train = [specs[s] for s in d.train_sequences]
    val = [specs[s] for s in (*d.val_sequences, *(x for p in d.val_splits for x in p))]
    columns = bt.parse_columns(config.benchmark.columns)
    evaluated = [specs[s] for c in columns for s in c.sequences]
    # At least 6 training towns (world seeds) mixing every preset of the columns.
    assert len({(s[1] == "waterway", s[2]) for s in train}) >= 6
    wanted = {"urban-loop", "urban-reverse", "urban-offset", "seasons-summer", "seasons-winter",
              "waterway"}  # fmt: skip
    assert wanted <= {s[1] for s in train} and wanted <= {s[1] for s in val}
    # Evaluation towns are neither training nor validation towns.
    seen = {(s[1] == "waterway", s[2]) for s in (*train, *val)}
    assert seen.isdisjoint((s[1] == "waterway", s[2]) for s in evaluated)
    # Three towns a column, each its own world seed; the seasons of a town share one seed.
    for c in columns:
        assert len(c.towns) >= 3
        assert len({specs[t[0]][2] for t in c.towns}) == len(c.towns)
        for town in c.towns:
            assert len({specs[s][2] for s in town}) == 1
    assert ("03", "04") in d.frame_groups and specs["03"][2] == specs["04"][2]
    assert d.mining == "hard" and d.augment
    for key in ("augment_crop", "augment_gamma", "augment_hue", "augment_blur",
                "augment_noise", "augment_point_dropout", "augment_point_jitter"):  # fmt: skip
        assert d[key] > 0, key
    # Frames a town no more than the earlier benchmark (400).
    assert max(s[3] for s in specs.values()) <= 400


def test_holdout_towns_are_new_towns_beside_the_usual_ones():
    usual, holdout = _config(), _config("late_fusion+holdout")
    assert holdout.model.name == "late_fusion"  # the variant's other parts still apply
    for key in ("train_sequences", "val_sequences", "val_splits", "frame_groups"):
        assert holdout.data[key] == usual.data[key], key
    specs = {s[0]: s for s in holdout.data.synthetic_sequences}
    usual_specs = {s[0]: s for s in usual.data.synthetic_sequences}
    # Training and validation keep their towns, the held-out ones get names of their own:
    # both sets live in one data root and the trained runs are scored as they are.
    d = usual.data
    kept = [*d.train_sequences, *d.val_sequences, *(s for pair in d.val_splits for s in pair)]
    assert all(specs[name] == usual_specs[name] for name in kept)
    old_cols = bt.parse_columns(usual.benchmark.columns)
    new_cols = bt.parse_columns(holdout.benchmark.columns)
    assert [c.name for c in new_cols] == [c.name for c in old_cols]
    assert [len(c.towns) for c in new_cols] == [len(c.towns) for c in old_cols]
    new_seqs = [s for c in new_cols for s in c.sequences]
    assert set(new_seqs).isdisjoint(usual_specs)
    # No held-out town is a town of training, validation or the usual evaluation.
    seen = {(s[1] == "waterway", s[2]) for s in usual_specs.values()}
    assert seen.isdisjoint((specs[s][1] == "waterway", specs[s][2]) for s in new_seqs)
    for old, new in zip(old_cols, new_cols, strict=True):
        assert [specs[t[0]][1] for t in new.towns] == [usual_specs[t[0]][1] for t in old.towns]


def test_spread_is_the_sample_std():
    assert bt.spread([0.9, 0.8, 0.7]) == pytest.approx(0.1)
    assert bt.spread([0.5]) == 0.0


def test_merge_gives_mean_and_spread_over_the_towns_and_renames_rows():
    bench = bt.merge(_columns(), _fake_results())
    assert bench["columns"] == ["same", "winter"]
    rows = bench["methods"]
    assert list(rows) == ["LCPR", "image branch", "untrained", "Scan Context", "pointnetvlad"]
    cell = rows["LCPR"]["same"]
    assert cell["max_f1"] == pytest.approx(0.8) and cell["max_f1_std"] == pytest.approx(0.1)
    assert (cell["max_f1_min"], cell["max_f1_max"]) == (0.7, 0.9)
    assert [t["sequence"] for t in cell["towns"]] == ["10", "11", "12"]
    assert rows["LCPR"]["winter"]["num_queries"] == 60 and cell["num_towns"] == 3
    assert rows["pointnetvlad"]["winter"]["max_f1"] == pytest.approx(0.9)


def test_row_names_keep_whose_search_is_verified():
    assert bt.row_name("LCPR image branch") == "image branch"
    assert bt.row_name("LCPR (untrained)") == "untrained"
    assert bt.row_name("LCPR + verification") == "LCPR + verification"
    assert bt.row_name("Scan Context + verification") == "Scan Context + verification"


def test_a_row_missing_on_one_town_gets_no_cell():
    results = _fake_results()
    del results["winter"][1]["methods"]["pointnetvlad"]
    bench = bt.merge(_columns(), results)
    assert "winter" not in bench["methods"]["pointnetvlad"]
    assert "same" in bench["methods"]["pointnetvlad"]


def test_behind_only_where_the_gap_exceeds_the_spread():
    bench = bt.merge(_columns(), _fake_results())
    verdicts = {(c["column"], c["row"]): c["verdict"] for c in bt.compare(bench)}
    assert verdicts[("same", "Scan Context")] == "behind"  # +0.19, spread 0.1
    assert verdicts[("winter", "pointnetvlad")] == "behind"  # +0.2, spread 0.05
    assert verdicts[("winter", "image branch")] == "within"  # +0.05, spread 0.1
    assert verdicts[("same", "pointnetvlad")] == "within"  # 0.0
    assert verdicts[("same", "untrained")] == "ahead"
    assert verdicts[("winter", "Scan Context")] == "ahead"  # -0.1, spread 0.05 (LCPR's)
    assert bt.shortfalls(bench) == [
        "same: Scan Context 0.990 (LCPR 0.800, spread 0.100)",
        "winter: pointnetvlad 0.900 (LCPR 0.700, spread 0.050)",
    ]


def test_targets_use_the_means():
    bench = bt.merge(_columns(), _fake_results())
    lines = bt.targets(bench)
    # The image branch's winter mean 0.7 equals LCPR's: "at least" holds.
    assert lines[0].endswith(": met")
    assert bt.learned_baselines(bench) == ["pointnetvlad"]
    # All columns but one (4 of 5 on the benchmark): 1 of 2 here; the tie on "same" counts.
    assert lines[1] == "fused mean >= pointnetvlad on 1 of 2 columns: met"
    bench["methods"]["pointnetvlad"]["same"]["max_f1"] = 0.81
    bench["methods"]["image branch"]["same"]["max_f1"] = 0.85
    lines = bt.targets(bench)
    assert "not met: same (image branch 0.850 > 0.800)" in lines[0]
    assert lines[1] == "fused mean >= pointnetvlad on 0 of 2 columns: not met"


def _with_whitened_rows(lifts):
    """The fake benchmark with a "+ whitening" row for each row of `lifts` ({row: lift}):
    its max F1 on every town lifted by that much."""
    results = _fake_results()
    for res in (*results["same"][:1], *results["winter"]):
        m = res["methods"]
        for row, lift in lifts.items():
            m[row + " + whitening"] = {s: _metrics(r["max_f1"] + lift) for s, r in m[row].items()}
    return bt.merge(_columns(), results)


def test_whitened_rows_are_compared_with_whitened_rows():
    bench = _with_whitened_rows({"LCPR": 0.15, "pointnetvlad": 0.0})
    # Post-processed rows are no rivals of the raw LCPR row, and the raw targets stay.
    assert bt.learned_baselines(bench) == ["pointnetvlad"]
    lines = bt.targets(bench)
    assert lines[1] == "fused mean >= pointnetvlad on 1 of 2 columns: met"
    # Whitened LCPR (0.95, 0.85) against whitened pointnetvlad (0.8, 0.9).
    assert lines[2] == ("LCPR + whitening mean >= pointnetvlad + whitening on 1 of 2 columns: met")
    assert len(lines) == 3


def test_whitened_lcpr_is_held_to_its_whitened_branches():
    bench = _with_whitened_rows({"LCPR": 0.15, "LCPR image branch": 0.1})
    assert "image branch + whitening" in bench["methods"]
    lines = bt.targets(bench)
    # LCPR + whitening (0.95, 0.85) against the whitened image branch (0.6, 0.8).
    assert lines[1] == "LCPR + whitening mean >= each own branch + whitening on every column: met"
    # Whitened branches are no rivals of the raw row (the raw target stays raw against raw).
    assert all("+ whitening" not in c["row"] for c in bt.compare(bench))
    bench["methods"]["image branch + whitening"]["winter"]["max_f1"] = 0.9
    assert bt.targets(bench)[1].endswith("not met: winter (image branch + whitening 0.900 > 0.850)")


def test_markdown_shows_mean_and_spread_the_rule_and_the_budget():
    bench = bt.merge(_columns(), _fake_results())
    bench["wall_time_s"] = 120.0
    bench["budget"] = "Budget of every trained row: 400 steps."
    chosen = {"power": -0.5, "validation": {"-0.25": 0.7, "-0.5": 0.8}}
    bench["whitening_powers"] = {"": {"LCPR + whitening": chosen}}
    table = bt.markdown(bench, recall_columns=("winter",))
    lines = table.splitlines()
    header = next(line for line in lines if line.startswith("| Method | same"))
    assert header == "| Method | same | winter | winter R@100%P | mean |"
    lcpr = next(line for line in lines if line.startswith("| LCPR |"))
    # The mean is of the columns' max F1 (0.8, 0.7), not of the recall column.
    assert lcpr == "| LCPR | 0.800 ± 0.100 | 0.700 ± 0.050 | 0.000 ± 0.000 | 0.750 |"
    assert "| Scan Context | **0.990 ± 0.000** |" in table
    assert "| LCPR | 0.700 - 0.900 | 0.650 - 0.750 |" in table
    rule = "behind (a gap larger than the larger std of the two rows) on: same: Scan Context"
    assert rule in table
    assert "Within the spread, no ranking (gap rival - LCPR): same: pointnetvlad (+0.000)" in table
    assert "same: 3 towns (10, 11, 12), 30 queries" in table
    assert "Budget of every trained row: 400 steps." in table
    assert "Target: fused mean >= pointnetvlad on 1 of 2 columns: met." in table
    assert "Wall time: 2.0 min" in table
    assert "chosen on the validation sequences" in table and "(LCPR + whitening -0.5)" in table


def test_columns_are_checked():
    with pytest.raises(ConfigError, match="expected 'loop' with one sequence"):
        bt.parse_columns((("seasons", "split", (("13",),)),))
    with pytest.raises(ConfigError, match="protocol 'knn'"):
        bt.parse_columns((("x", "knn", ("10",)),))
    # One town given as its sequences.
    (col,) = bt.parse_columns((("s", "split", ("13", "14")),))
    assert col.towns == (("13", "14"),) and col.sequences == ("13", "14")


def test_budget_text_states_steps_batch_and_augmentation():
    from lcpr_jax.experiments.cross_scene import budget_text

    text = budget_text(_config())
    assert "200 steps, batch 8 tuples of 4" in text
    assert "hard negatives (refreshed every 50 steps" in text
    assert "crop-resize 0.1" in text and "dropout 0.1" in text
    assert "07, 08, 09, 12, 10->11" in text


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


# (arguments, words of the one sentence); each was a traceback or absl's usage text
# (exit 1), and a misspelt variant was only found after the LCPR row had trained.
BAD_COMMANDS = {
    "unknown key": (["--config.data.d_poss=1"], ["--config.data.d_poss=1", "--config.data.d_pos?"]),
    "missing config": (["--config=configs/nonexist.py"], ["configs/nonexist.py", "not found"]),
    "unknown variant": ([f"--config={CONFIG_FILE}:nosuch"], ["nosuch"]),
    "positional": (["extra"], ["unexpected arguments ['extra']"]),
    "unknown row": (
        ["--runs-variants=pointnetvlad,pointnetvald"],
        ["--runs-variants pointnetvald"],
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_COMMANDS))
def test_a_bad_command_is_one_sentence_before_any_town(tmp_path, case):
    args, words = BAD_COMMANDS[case]
    root = tmp_path / "data"
    proc = subprocess.run(
        [sys.executable, "-m", "lcpr_jax.experiments.cross_scene", *args,
         f"--workdir={tmp_path / 'run'}", f"--config.data.root={root}"],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and all(w in errors[0] for w in words), proc.stderr[-3000:]
    assert not root.exists() and not (tmp_path / "run").exists()


@pytest.mark.slow
def test_cross_scene_command_at_tiny_size(tmp_path):
    """Two towns a column at the tiny size, two training steps: every row on every column,
    mean and spread from both towns."""
    workdir = tmp_path / "run"
    proc = subprocess.run(
        [
            sys.executable, "-m", "lcpr_jax.experiments.cross_scene", f"--workdir={workdir}",
            f"--config={CONFIG_FILE}:tiny", f"--config.data.root={tmp_path / 'data'}",
            "--config.train.max_steps=2",
        ],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=1800,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    bench = json.loads((workdir / "benchmark.json").read_text())
    columns = [c[0] for c in _config("tiny").benchmark.columns]
    assert bench["columns"] == columns
    for row in ("LCPR", "image branch", "point branch", "fusion branch", "untrained",
                "Scan Context"):  # fmt: skip
        assert set(bench["methods"][row]) == set(columns), row
        for cell in bench["methods"][row].values():
            assert cell["num_towns"] == 2 and math.isfinite(cell["max_f1"])
            assert cell["max_f1_min"] <= cell["max_f1"] <= cell["max_f1_max"]
    assert bench["methods"]["LCPR"]["summer -> winter"]["num_revisits"] > 0
    assert bench["methods"]["LCPR"]["waterway"]["num_revisits"] > 0
    assert (workdir / "benchmark.md").read_text() in proc.stdout
    assert "waterway R@100%P" in bench["table"] and "Budget of every trained row" in bench["table"]


def test_pool_takes_every_town_of_every_run(tmp_path):
    from lcpr_jax.experiments import pool_benchmarks

    first = bt.merge(_columns(), _fake_results())
    results = _fake_results()
    for res in (*results["same"][:1], *results["winter"]):
        for per_seq in res["methods"].values():
            for m in per_seq.values():
                m["max_f1"] -= 0.1  # a second training run, 0.1 worse everywhere
    second = bt.merge(_columns(), results)
    del second["methods"]["pointnetvlad"]["winter"]
    pooled = bt.pool({"s0": first, "s1": second})
    cell = pooled["methods"]["LCPR"]["same"]
    assert cell["num_towns"] == 6 and cell["max_f1"] == pytest.approx(0.75)
    assert [t["sequence"] for t in cell["towns"]][:4] == ["s0/10", "s0/11", "s0/12", "s1/10"]
    assert cell["max_f1_std"] == pytest.approx(bt.spread([0.9, 0.8, 0.7, 0.8, 0.7, 0.6]))
    assert "winter" not in pooled["methods"]["pointnetvlad"]  # one run lacks it: no cell
    # A row the same in every run (Scan Context is not trained) counts its towns once: the
    # copies would shrink its std (0.1 over 0.9 / 0.8 / 0.7, 0.089 over two copies of them).
    same_again = bt.merge(_columns(), _fake_results())
    once = bt.pool({"s0": first, "s1": same_again})["methods"]["LCPR"]["same"]
    assert [t["sequence"] for t in once["towns"]] == ["s0/10", "s0/11", "s0/12"]
    assert once["max_f1_std"] == pytest.approx(bt.spread([0.9, 0.8, 0.7]))
    other = bt.merge(_columns()[:1], {"same": _fake_results()["same"]})
    with pytest.raises(ConfigError, match="other columns or towns"):
        bt.pool({"s0": first, "x": other})

    for name, bench, power in (("s0", first, -0.25), ("s1", second, -0.5)):
        bench["whitening_powers"] = {"": {"LCPR + whitening": {"power": power}}}
        (tmp_path / name).mkdir()
        (tmp_path / name / "benchmark.json").write_text(json.dumps(bench))
    out = tmp_path / "pooled"
    code = pool_benchmarks.main([str(tmp_path / "s0"), str(tmp_path / "s1"), "--out", str(out)])
    assert code == 0
    table = (out / "benchmark.md").read_text()
    assert "2 training runs pooled" in table and "| LCPR | 0.750 ± " in table
    assert "s0: Whitened rows: power -0.25 " in table and "s1: Whitened rows: power -0.5 " in table
    # Each run's mean of the columns beside the pooled one; a row lacking a column has none.
    assert "| Method | s0 | s1 | pooled |" in table
    assert "| LCPR | 0.750 | 0.650 | 0.700 |" in table
    assert "| pointnetvlad | 0.850 | - | - |" in table
    assert json.loads((out / "benchmark.json").read_text())["pooled"] == ["s0", "s1"]
    assert pool_benchmarks.main([str(tmp_path / "missing"), "--out", str(out)]) == 2


def _benchmark_dirs(tmp_path, *names):
    """Workdirs holding the same benchmark.json of the fake results."""
    bench = bt.merge(_columns(), _fake_results())
    for name in names:
        (tmp_path / name).mkdir()
        (tmp_path / name / "benchmark.json").write_text(json.dumps(bench))
    return bench


def _broken_cell(bench):
    del bench["methods"]["LCPR"]["same"]["towns"][1]["max_f1"]
    return bench


@pytest.mark.parametrize(
    ("make", "said"),
    [
        (lambda bench: [], "(a JSON list, expected an object)"),
        (lambda bench: {}, "(no 'columns' list)"),
        (lambda bench: {**bench, "methods": []}, "(no 'methods' object)"),
        (_broken_cell, "(methods['LCPR']['same'] town 2 (11) has no number 'max_f1')"),
    ],
)
def test_pool_names_the_benchmark_file_and_what_it_lacks(tmp_path, capsys, make, said):
    from lcpr_jax.experiments import pool_benchmarks

    bench = _benchmark_dirs(tmp_path, "s0", "s1")
    bad = tmp_path / "s1" / "benchmark.json"
    bad.write_text(json.dumps(make(bench)))
    out = tmp_path / "pooled"
    assert pool_benchmarks.main([str(tmp_path / "s0"), str(tmp_path / "s1"), "--out", str(out)])
    err = capsys.readouterr().err
    assert err == (
        f"error: {bad}: not a benchmark written by lcpr_jax.experiments.cross_scene {said}\n"
    )
    assert not out.exists()


def test_pool_refuses_an_out_that_is_a_file_an_input_or_a_run(tmp_path, capsys):
    from lcpr_jax.experiments import pool_benchmarks

    _benchmark_dirs(tmp_path, "s0", "s1", "s2")
    inputs = [str(tmp_path / "s0"), str(tmp_path / "s1")]
    own = (tmp_path / "s1" / "benchmark.json").read_text()
    a_file = tmp_path / "notes.txt"
    a_file.write_text("mine")
    # The input named another way (through "..") is still the input.
    for out, said in (
        (a_file, f"--out {a_file}: is a file, expected a folder"),
        (tmp_path / "s0" / ".." / "s1", "is the input"),
        (tmp_path / "s2", "holds a benchmark.json that this command did not write"),
    ):
        assert pool_benchmarks.main([*inputs, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"error: --out {out}: ") and said in err and err.count("\n") == 1
    assert a_file.read_text() == "mine" and (tmp_path / "s1" / "benchmark.json").read_text() == own
    assert (tmp_path / "s2" / "benchmark.json").read_text() == own
    # An earlier pooled benchmark is this command's own output: a rerun replaces it.
    out = tmp_path / "pooled"
    assert pool_benchmarks.main([*inputs, "--out", str(out)]) == 0
    assert pool_benchmarks.main([*inputs, "--out", str(out)]) == 0


def test_pool_refuses_runs_of_different_descriptors_and_keeps_the_line(tmp_path, capsys):
    """Runs scored with eval.branches=points,fusion and runs scored whole both name their
    primary row "LCPR": pooling them would mix two descriptors in one row."""
    from lcpr_jax.experiments import pool_benchmarks

    bench = _benchmark_dirs(tmp_path, "s0", "s1")
    pair = {**bench, "descriptor_branches": ["points", "fusion"]}
    (tmp_path / "s1" / "benchmark.json").write_text(json.dumps(pair))
    out = tmp_path / "pooled"
    inputs = [str(tmp_path / "s0"), str(tmp_path / "s1")]
    assert pool_benchmarks.main([*inputs, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "different descriptors (eval.branches: s0 all, s1 points + fusion)" in err
    assert not out.exists()
    (tmp_path / "s0" / "benchmark.json").write_text(json.dumps(pair))
    assert pool_benchmarks.main([*inputs, "--out", str(out)]) == 0
    pooled = json.loads((out / "benchmark.json").read_text())
    assert pooled["descriptor_branches"] == ["points", "fusion"]
    assert "its points + fusion branches alone (eval.branches)" in pooled["table"]
