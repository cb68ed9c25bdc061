"""Weight averaging of a run's checkpoints: the mean it writes, the run folder it makes, and
its one-sentence errors."""

import json

import jax
import numpy as np
import pytest

from lcpr_jax.errors import CheckpointError, OutputError
from lcpr_jax.runs import average
from lcpr_jax.runs.checkpoints import load_variables
from tests.runs.test_checkpoints import _saved_run
from tests.train.tiny_data import tiny_config


def _assert_mean_of_steps_2_and_3(run, mean) -> dict:
    """Each saved step adds 1.0 to every parameter: the mean of steps 2 and 3 is step 2 +
    0.5. Returns step 2's variables."""
    _, step2 = load_variables(run, str(run / "checkpoints" / "2"))
    jax.tree.map(
        lambda m, s: np.testing.assert_allclose(m, np.asarray(s) + 0.5, rtol=1e-6),
        mean["params"],
        step2["params"],
    )
    return step2


def test_average_of_the_last_checkpoints_is_their_mean(tmp_path):
    run, out = tmp_path / "run", tmp_path / "avg"
    _saved_run(run, tiny_config(keep_checkpoints=3), steps=(1, 2, 3))
    assert average.main(["--workdir", str(run), "--out", str(out), "--last", "2"]) == 0
    config, mean = load_variables(out, "best")
    step2 = _assert_mean_of_steps_2_and_3(run, mean)
    # BatchNorm statistics are averaged too (all steps share them here).
    jax.tree.map(np.testing.assert_array_equal, mean["batch_stats"], step2["batch_stats"])
    assert "weights of steps 2+3 averaged" in config.variant
    assert json.loads((out / "average.json").read_text())["averaged_steps"] == [2, 3]
    assert sorted(p.name for p in (out / "best").iterdir()) == ["3"]


def test_errors_name_the_step_or_folder(tmp_path, capsys):
    run = tmp_path / "run"
    _saved_run(run, tiny_config(keep_checkpoints=3), steps=(1, 2))
    with pytest.raises(CheckpointError, match="no step 5; kept steps: 1, 2"):
        average.average_run(run, tmp_path / "avg", steps=[1, 5])
    with pytest.raises(OutputError, match="inside the run averaged"):
        average.average_run(run, run)
    assert average.main(["--workdir", str(tmp_path / "none"), "--out", str(tmp_path / "o")]) == 2
    assert (
        capsys.readouterr()
        .err.strip()
        .endswith("no checkpoints folder; train first or check --workdir")
    )
    with pytest.raises(CheckpointError, match="different variables"):
        average.average_variables([{"a": np.ones(2)}, {"b": np.ones(2)}])


def _average_cli(run, out, *extra):
    return average.main(["--workdir", str(run), "--out", str(out), *extra])


def _files(folder):
    return {p.relative_to(folder): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def test_out_inside_the_run_or_a_file_is_refused_and_nothing_changes(tmp_path, capsys):
    run = tmp_path / "run"
    _saved_run(run, tiny_config(keep_checkpoints=3), steps=(1, 2))
    before = _files(run)
    for out in (run / "config.json", run / "checkpoints" / "2", run / "new"):
        assert _average_cli(run, out) == 2
        err = capsys.readouterr().err
        assert err == f"error: --out {out}: inside the run averaged ({run}), which is only read\n"
    assert _files(run) == before and not (run / "new").exists()
    a_file = tmp_path / "notes.txt"
    a_file.write_text("mine")
    assert _average_cli(run, a_file) == 2
    assert capsys.readouterr().err == f"error: --out {a_file}: is a file, expected a folder\n"
    assert a_file.read_text() == "mine"


def test_out_holding_another_run_is_refused(tmp_path, capsys):
    run, other = tmp_path / "run", tmp_path / "other"
    _saved_run(run, tiny_config(keep_checkpoints=3), steps=(1, 2))
    _saved_run(other, tiny_config(keep_checkpoints=3), steps=(1, 2))
    before = _files(other)
    assert _average_cli(run, other) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: --out {other}: holds files and is not an earlier output")
    assert err.count("\n") == 1 and _files(other) == before
    # An earlier average of another run is not this command's earlier output either.
    avg = tmp_path / "avg"
    assert _average_cli(other, avg, "--last", "2") == 0
    assert _average_cli(run, avg) == 2
    assert "not an earlier output of this command for" in capsys.readouterr().err
    # Nor is one the user added a file to (an evaluation, say).
    (avg / "eval").mkdir()
    assert _average_cli(other, avg) == 2


def test_a_rerun_replaces_its_own_earlier_output(tmp_path):
    run, out = tmp_path / "run", tmp_path / "avg"
    _saved_run(run, tiny_config(keep_checkpoints=3), steps=(1, 2, 3))
    out.mkdir()  # an empty folder is taken
    assert _average_cli(run, out, "--steps", "1", "3") == 0
    # The same last step 3: the new mean (steps 2 and 3) replaces best/3, not kept beside it.
    assert _average_cli(run, out, "--last", "2") == 0
    _, mean = load_variables(out, "best")
    _assert_mean_of_steps_2_and_3(run, mean)
    assert json.loads((out / "average.json").read_text())["averaged_steps"] == [2, 3]
    assert sorted(p.name for p in out.iterdir()) == [
        "average.json", "best", "checkpoints", "config.json"
    ]  # fmt: skip
    assert not any((out / "checkpoints").iterdir()) and [
        p.name for p in (out / "best").iterdir()
    ] == ["3"]
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


@pytest.mark.parametrize("last", ["0", "-1"])
def test_last_must_be_at_least_one(tmp_path, capsys, last):
    run = tmp_path / "run"
    _saved_run(run, tiny_config(keep_checkpoints=3), steps=(1, 2))
    assert _average_cli(run, tmp_path / "avg", "--last", last) == 2
    assert capsys.readouterr().err == f"error: --last: {last}, expected an integer >= 1\n"
    assert not (tmp_path / "avg").exists()


def test_help_shows_the_whole_first_paragraph(capsys):
    with pytest.raises(SystemExit):
        average.main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "Izmailov et al. 2018, done after training from the kept step folders)." in text
    assert "an earlier output of this command for the same --workdir" in text
