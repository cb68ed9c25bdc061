"""Output paths that cannot be written: `writable_dir` / `writable_file` say so in one
sentence naming the path, and the commands check them before any work (one `error:` line,
no traceback, nothing made). A path under a regular file is unwritable for every user,
root included, so no test here depends on permission bits or chattr."""

from __future__ import annotations

from pathlib import Path

import pytest

from lcpr_jax.errors import LcprError, OutputError, writable_dir, writable_file
from tests.test_cli_errors import _run

REPO = Path(__file__).resolve().parents[1]
TINY = str(REPO / "configs" / "default.py") + ":tiny"


@pytest.fixture
def afile(tmp_path):
    """A regular file where a folder is expected."""
    path = tmp_path / "afile"
    path.write_text("keep me")
    return path


def _listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def test_a_file_where_a_folder_is_expected(afile):
    with pytest.raises(OutputError, match=rf"^--out {afile}: is a file, expected a folder$"):
        writable_dir(afile, "--out")
    assert afile.read_text() == "keep me"
    assert issubclass(OutputError, LcprError)


def test_a_folder_under_a_file_names_the_file(afile):
    with pytest.raises(OutputError) as err:
        writable_dir(afile / "sub" / "deeper", "--workdir")
    assert (
        str(err.value)
        == f"--workdir {afile / 'sub' / 'deeper'}: {afile} is a file, expected a folder"
    )
    with pytest.raises(OutputError, match=f"{afile} is a file, expected a folder"):
        writable_file(afile / "loops.g2o", "--out")


def test_a_missing_folder_is_made_and_left_empty(tmp_path):
    out = tmp_path / "a" / "b"
    assert writable_dir(out, "--out") == out
    assert out.is_dir() and not any(out.iterdir())  # the probe file is gone


def test_without_create_nothing_is_left_behind(tmp_path):
    (tmp_path / "a").mkdir()
    assert writable_dir(tmp_path / "a" / "b" / "c", "--out", create=False) == tmp_path / "a/b/c"
    assert writable_file(tmp_path / "x" / "loops.g2o", "--out") == tmp_path / "x/loops.g2o"
    assert _listing(tmp_path) == ["a"]


def test_an_existing_file_is_checked_and_kept(tmp_path, afile):
    assert writable_file(afile, "--out") == afile
    assert afile.read_text() == "keep me"
    with pytest.raises(OutputError, match=rf"^--out {tmp_path}: is a folder, expected a file$"):
        writable_file(tmp_path, "--out")


def _one_error_line(err: str, *words: str) -> str:
    assert "Traceback" not in err, err[-4000:]
    lines = [line for line in err.splitlines() if line.startswith("error: ")]
    assert len(lines) == 1, err[-4000:]
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


def test_export_checks_out_before_the_checkpoint(tmp_path, afile, capsys):
    from lcpr_jax.export.__main__ import main

    # No checkpoint either: the output is checked first, before anything is restored.
    assert main(["--workdir", str(tmp_path / "none"), "--out", str(afile / "sub")]) == 2
    err = capsys.readouterr().err
    line = _one_error_line(err, f"--out {afile / 'sub'}", "is a file, expected a folder")
    assert err == line + "\n"
    assert _listing(tmp_path) == ["afile"]


def test_loops_checks_out_before_searching(tmp_path, afile, capsys):
    from lcpr_jax.evaluation.loops import main

    argv = ["--workdir", str(tmp_path / "none"), "--sequence", "00"]
    assert main([*argv, "--out", str(afile / "loops.g2o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err == _one_error_line(err, f"--out {afile / 'loops.g2o'}", str(afile)) + "\n"


def test_prepare_checks_out_before_reading(tmp_path, afile, capsys):
    from lcpr_jax.data.prepare import main

    argv = ["--format", "kitti", "--root", str(tmp_path / "no_data"), "--sequences", "00"]
    assert main([*argv, "--out", str(afile / "cache"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err == _one_error_line(err, f"--out {afile / 'cache'}", "is a file") + "\n"
    assert _listing(tmp_path) == ["afile"]


def test_evaluate_checks_out_before_evaluating(tmp_path, afile):
    out = afile / "eval"
    result = _run(
        "evaluate.py",
        f"--config={TINY}",
        f"--config.data.root={tmp_path / 'synth'}",
        "--workdir",
        str(tmp_path / "run"),
        "--out",
        str(out),
        "--no-scan-context",
        cwd=tmp_path,
    )
    assert result.returncode == 2, result.stderr[-4000:]
    _one_error_line(result.stderr, f"--out {out}", f"{afile} is a file, expected a folder")
    assert _listing(tmp_path) == ["afile"]  # no data generated, no workdir made


def test_train_checks_the_workdir_before_generating_data(tmp_path, afile):
    result = _run(
        "train.py",
        f"--config={TINY}",
        f"--config.data.root={tmp_path / 'synth'}",
        "--workdir",
        str(afile),
        cwd=tmp_path,
    )
    assert result.returncode == 2, result.stderr[-4000:]
    _one_error_line(result.stderr, f"--workdir {afile}: is a file, expected a folder")
    assert _listing(tmp_path) == ["afile"] and afile.read_text() == "keep me"
