"""evaluate(): every row and file on a tiny cached sequence; evaluate.py's error exit."""

import json
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import orbax.checkpoint as ocp
import pytest

from configs.default import get_config
from lcpr_jax.data.cache import write_sequence_cache
from lcpr_jax.evaluation.run import evaluate
from lcpr_jax.runs.config_store import write_config
from lcpr_jax.runs.saved_evaluation import saved_threshold
from tests.evaluation.toy import ToyNet

REPO = Path(__file__).resolve().parents[2]
BRANCH_ROWS = ("LCPR image branch", "LCPR point branch", "LCPR fusion branch")


def _tiny_cache(tmp_path, config, n=64):
    """A square route driven twice; scans and images a noisy function of the place."""
    d = config.data
    rng = np.random.default_rng(0)
    t = np.arange(n) % (n // 2)
    positions = np.stack([10.0 * t, np.zeros(n), np.zeros(n)], axis=1)
    base_pts = rng.normal(0, 15, (n // 2, d.num_points, 3)).astype(np.float32)
    base_img = rng.integers(0, 255, (n // 2, *d.image_size, 3))
    points = base_pts[t] + rng.normal(0, 0.3, (n, d.num_points, 3)).astype(np.float32)
    images = np.clip(base_img[t] + rng.integers(-10, 10, base_img[t].shape), 0, 255)
    return write_sequence_cache(
        tmp_path / "cache" / "01",
        images.astype(np.uint8),
        points,
        positions,
        np.arange(n, dtype=np.float64),
        {"sequence": "01"},
    )


def _save_best(workdir, config, variables):
    """A "best" checkpoint as the training loop lays it out: variables under best/<step>."""
    write_config(workdir, config)
    with ocp.CheckpointManager(
        (workdir / "best").absolute(), options=ocp.CheckpointManagerOptions(create=True)
    ) as mngr:
        mngr.save(3, args=ocp.args.Composite(variables=ocp.args.StandardSave(variables)))
        mngr.wait_until_finished()


def _init_frame(config):
    """One (image, points) frame of the config's sizes: what the toy network is built on."""
    h, w = config.data.image_size
    return np.zeros((1, h, w, 3), np.float32), np.ones((1, config.data.num_points, 3))


def _whitened_setup(tmp_path, power):
    """The tiny config with whitening `power` fitted on sequence "00", caches of "00"
    (training) and "01" (queries), and the toy network."""
    config = get_config("tiny")
    config.eval.min_gap = 8
    config.eval.whiten_power = power
    config.data.train_sequences = ("00",)
    train = _tiny_cache(tmp_path / "a", config)
    query = _tiny_cache(tmp_path / "b", config)
    return config, train, query, ToyNet()


def test_evaluate_writes_every_row_and_file(tmp_path):
    config = get_config("tiny")
    config.eval.min_gap = 8
    cache = _tiny_cache(tmp_path, config)
    model = ToyNet()
    frame = _init_frame(config)
    workdir, other = tmp_path / "run", tmp_path / "ablation"
    _save_best(workdir, config, model.init(jax.random.key(1), *frame))
    ablation = get_config("tiny+lidar_only")
    _save_best(other, ablation, model.init(jax.random.key(2), *frame))
    results = evaluate(
        config, workdir, "best", runs=[other], caches={"01": cache}, progress=False, model=model
    )
    methods = results["methods"]
    assert list(methods) == [
        "LCPR",
        "LCPR image branch",
        "LCPR point branch",
        "LCPR fusion branch",
        "LCPR (untrained)",
        "tiny+lidar_only",
        "Scan Context",
    ]
    for per_seq in methods.values():
        r = per_seq["01"]
        assert r["num_queries"] == 64 - 8 and r["num_revisits"] == 32
        assert 0 <= r["max_f1"] <= 1
    # Checkpoint (seed 1), ablation (seed 2) and untrained (config.seed 0) are different nets.
    assert methods["LCPR"]["01"] != methods["LCPR (untrained)"]["01"]
    assert methods["LCPR"]["01"] != methods["tiny+lidar_only"]["01"]
    # Scan Context sees the same scans (plus noise) at revisits: it must find most.
    assert methods["Scan Context"]["01"]["recall_at"]["1"] > 0.8
    out = workdir / "eval"
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk["methods"] == methods
    table = (out / "results.md").read_text()
    assert "| Scan Context |" in table and "| Method | 01 |" in table
    assert (out / "pr_01.png").stat().st_size > 1000
    assert saved_threshold(workdir) == pytest.approx(methods["LCPR"]["01"]["threshold_at_max_f1"])


def test_runs_entry_names_its_checkpoint(tmp_path):
    from lcpr_jax.errors import CheckpointError
    from lcpr_jax.evaluation.run import split_run

    assert split_run("runs/a@latest") == (Path("runs/a"), "latest")
    assert split_run("runs/a") == split_run("runs/a@best") == (Path("runs/a"), "best")
    assert split_run("runs/x@y") == (Path("runs/x@y"), "best")  # '@' in a folder name
    config = get_config("tiny")
    other = tmp_path / "ablation"
    # No checkpoints/ folder: @latest looks there and says so before any data is read.
    with pytest.raises(CheckpointError, match="ablation/checkpoints: no checkpoint found"):
        evaluate(config, tmp_path / "none", "none", runs=[f"{other}@latest"], caches={})


@pytest.mark.slow
def test_evaluate_real_tiny_network_untrained(tmp_path):
    config = get_config("tiny")
    config.eval.min_gap = 8
    cache = _tiny_cache(tmp_path, config)
    results = evaluate(
        config, tmp_path / "run", "none", caches={"01": cache}, progress=False, tsne=True
    )
    assert list(results["methods"])[:4] == [
        "LCPR (untrained)",
        "LCPR image branch (untrained)",
        "LCPR point branch (untrained)",
        "LCPR fusion branch (untrained)",
    ]
    assert (tmp_path / "run" / "eval" / "tsne_01.png").is_file()


def test_evaluate_cli_missing_checkpoint_exits_2(tmp_path):
    env = {"JAX_PLATFORMS": "cpu", "PATH": "/usr/bin:/bin"}
    proc = subprocess.run(
        [
            sys.executable,
            "evaluate.py",
            "--config",
            "configs/default.py:tiny",
            "--workdir",
            str(tmp_path / "nothing"),
            "--sequences",
            "01",
            "--no-scan-context",
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith("error:")


def test_evaluate_split_protocol_with_database_and_query_sequences(tmp_path):
    config = get_config("tiny")
    config.model.branches = ("points",)
    config.eval.tiny_images = True
    db = _tiny_cache(tmp_path / "a", config)
    query = _tiny_cache(tmp_path / "b", config)  # the same places again (same seed)
    results = evaluate(
        config,
        tmp_path / "run",
        "none",
        protocol="split",
        sequences=["00", "01"],
        caches={"00": db, "01": query},
        progress=False,
        model=ToyNet(),
    )
    assert results["sequences"] == ["01"] and results["database"] == {"01": ["00"]}
    assert list(results["methods"]) == ["LCPR (untrained)", "Scan Context", "tiny images"]
    sc = results["methods"]["Scan Context"]["01"]
    assert sc["num_queries"] == sc["num_revisits"] == 64 and sc["recall_at"]["1"] > 0.9
    # The images are the same places' patterns with a little noise: a camera row finds them.
    assert results["methods"]["tiny images"]["01"]["recall_at"]["1"] > 0.9


def test_whitening_row_file_and_what_the_loop_detector_reads(tmp_path):
    from lcpr_jax.errors import ConfigError
    from lcpr_jax.retrieval.whitening import fit_whitening
    from lcpr_jax.runs.saved_evaluation import has_saved_whitening, saved_whitening

    config, train, query, model = _whitened_setup(tmp_path, -0.5)
    frame = _init_frame(config)
    workdir = tmp_path / "run"
    _save_best(workdir, config, model.init(jax.random.key(1), *frame))
    results = evaluate(
        config,
        workdir,
        "best",
        caches={"00": train, "01": query},
        scan_context=False,
        progress=False,
        model=model,
    )
    assert list(results["methods"])[:2] == ["LCPR", "LCPR + whitening"]
    white_row = results["methods"]["LCPR + whitening"]["01"]
    assert white_row != results["methods"]["LCPR"]["01"]
    assert results["whitening"] == {
        "file": "whitening.npz",
        "power": -0.5,
        "dims": 8,
        "fitted_on": ["00"],
        "frames": 64,
    }
    # The saved whitening is the one fitted on the training sequence's descriptors.
    from lcpr_jax.embed import embed_sequence
    from lcpr_jax.runs.checkpoints import load_variables

    variables = load_variables(workdir, "best")[1]
    train_desc = embed_sequence(model, variables, train, config.data, 16, False)
    saved = saved_whitening(workdir, "best")
    np.testing.assert_allclose(
        saved(train_desc), fit_whitening(train_desc, -0.5)(train_desc), atol=1e-5
    )
    assert saved_threshold(workdir, whitened=True) == pytest.approx(
        white_row["threshold_at_max_f1"]
    )
    # LoopDetector.from_checkpoint's default: whiten when this checkpoint has a whitening.
    assert has_saved_whitening(workdir, "best") and not has_saved_whitening(workdir, "latest")
    with pytest.raises(ConfigError, match="fitted for checkpoint best, not latest"):
        saved_whitening(workdir, "latest")
    with pytest.raises(ConfigError, match="no whitening was fitted"):
        saved_whitening(tmp_path / "elsewhere", "best")


def test_whitening_reuses_an_evaluated_training_sequence(tmp_path):
    from lcpr_jax.embed import embed_sequence
    from lcpr_jax.retrieval.whitening import fit_whitening
    from lcpr_jax.runs.saved_evaluation import saved_whitening

    config = get_config("tiny")
    config.eval.min_gap = 8
    config.eval.whiten_power = -0.25
    config.data.train_sequences = ("01",)  # evaluated too: its descriptors are not redone
    cache = _tiny_cache(tmp_path, config)
    model = ToyNet()
    frame = _init_frame(config)
    variables = model.init(jax.random.key(1), *frame)
    _save_best(tmp_path / "run", config, variables)
    results = evaluate(
        config,
        tmp_path / "run",
        "best",
        caches={"01": cache},
        scan_context=False,
        progress=False,
        model=model,
    )
    assert results["whitening"]["fitted_on"] == ["01"] and results["whitening"]["frames"] == 64
    desc = embed_sequence(model, variables, cache, config.data, 16, False)
    np.testing.assert_allclose(
        saved_whitening(tmp_path / "run", "best")(desc),
        fit_whitening(desc, -0.25)(desc),
        atol=1e-5,
    )


def test_runs_rows_get_their_own_whitening_once(tmp_path):
    """A `runs` row is whitened by a fit on its own training descriptors (like with like
    against "LCPR + whitening"); a `whitenings` dict carries the fits to the next call."""
    from lcpr_jax.embed import embed_sequence
    from lcpr_jax.retrieval import metrics
    from lcpr_jax.retrieval.whitening import fit_whitening

    config, train, query, model = _whitened_setup(tmp_path, -0.5)
    frame = _init_frame(config)
    workdir, other = tmp_path / "run", tmp_path / "ablation"
    _save_best(workdir, config, model.init(jax.random.key(1), *frame))
    ablation = get_config("tiny+lidar_only")
    ablation.data.train_sequences = ("00",)
    other_vars = model.init(jax.random.key(2), *frame)
    _save_best(other, ablation, other_vars)
    fits = {}
    kwargs = dict(runs=[other], scan_context=False, progress=False, model=model, whitenings=fits)
    results = evaluate(config, workdir, "best", caches={"00": train, "01": query}, **kwargs)
    methods = results["methods"]
    assert list(methods)[-2:] == ["tiny+lidar_only", "tiny+lidar_only + whitening"]
    assert set(fits) == {"LCPR", *BRANCH_ROWS, "tiny+lidar_only"}
    # The run's row scored by hand: its own training descriptors fit its whitening.
    white = fit_whitening(embed_sequence(model, other_vars, train, config.data, 16, False), -0.5)
    q = white(embed_sequence(model, other_vars, query, config.data, 16, False))
    e = config.eval
    expected = metrics.loop_closure_pr(q, np.asarray(query.positions), e.d_pos, e.min_gap)
    got = methods["tiny+lidar_only + whitening"]["01"]
    assert got["max_f1"] == pytest.approx(expected.max_f1, abs=1e-6)
    assert got != methods["tiny+lidar_only"]["01"]
    # A second call without the training sequence reuses both fits instead of refitting.
    again = evaluate(config, workdir, "best", caches={"01": query}, **kwargs)["methods"]
    for row in ("LCPR + whitening", "tiny+lidar_only + whitening"):
        assert again[row]["01"] == methods[row]["01"]


def test_branch_rows_get_their_own_whitening(tmp_path):
    """Each branch row is whitened by a fit on that branch's own training descriptors, so
    that "LCPR + whitening" meets its branches alike; eval.whiten_branches=False: raw only."""
    from lcpr_jax.retrieval import metrics
    from lcpr_jax.retrieval.whitening import fit_whitening

    config, train, query, model = _whitened_setup(tmp_path, -0.5)
    variables = model.init(jax.random.key(1), *_init_frame(config))
    _save_best(tmp_path / "run", config, variables)
    kwargs = dict(caches={"00": train, "01": query}, scan_context=False, progress=False)
    methods = evaluate(config, tmp_path / "run", "best", model=model, **kwargs)["methods"]
    assert list(methods) == [
        "LCPR",
        "LCPR + whitening",
        *(r for row in BRANCH_ROWS for r in (row, row + " + whitening")),
        "LCPR (untrained)",
    ]

    def points_branch(cache):
        out = model.apply(
            variables,
            np.asarray(cache.images, np.float32),
            np.asarray(cache.points, np.float32),
            method="branch_descriptors",
        )
        return np.asarray(out["points"])

    q = fit_whitening(points_branch(train), -0.5)(points_branch(query))
    e = config.eval
    expected = metrics.loop_closure_pr(q, np.asarray(query.positions), e.d_pos, e.min_gap)
    got = methods["LCPR point branch + whitening"]["01"]
    assert got["max_f1"] == pytest.approx(expected.max_f1, abs=1e-6)
    assert got["threshold_at_max_f1"] == pytest.approx(expected.threshold_at_max_f1, abs=1e-5)
    config.eval.whiten_branches = False
    raw_only = evaluate(config, tmp_path / "run", "best", model=model, **kwargs)["methods"]
    assert [r for r in raw_only if r.endswith(" + whitening")] == ["LCPR + whitening"]
    assert raw_only["LCPR point branch"] == methods["LCPR point branch"]
