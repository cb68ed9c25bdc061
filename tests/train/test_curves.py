"""Training-curve plot from metrics.jsonl."""

import json

import pytest

from lcpr_jax.errors import DataError
from lcpr_jax.train.curves import curve_series, main, plot_curves
from lcpr_jax.train.metrics_log import read_metrics_file as read_metrics


def _write(path, records, tail=""):
    path.write_text("".join(json.dumps(r) + "\n" for r in records) + tail)


def test_plot_writes_a_png(tmp_path):
    _write(
        tmp_path / "metrics.jsonl",
        [
            {"step": 1, "loss": 0.4, "active": 1.0},
            {"step": 10, "loss": 0.2, "active": 0.5},
            {"step": 10, "val_max_f1": 0.6, "val_recall@1": 0.5},
        ],
    )
    out = plot_curves(tmp_path)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_series_show_triplet_statistics_branches_and_mining():
    records = [
        {"step": 1, "loss": 0.4, "active": 1.0, "pos_dist": 0.3, "neg_dist": 0.5},
        {"step": 10, "loss": 0.2, "active": 0.5, "pos_dist": 0.2, "neg_dist": 0.9},
        {"step": 10, "mining_s": 1.5, "mined_neg_dist": 0.4},
        {"step": 10, "val_max_f1": 0.6, "val_max_f1_image": 0.2, "val_max_f1_points": 0.7},
    ]
    panels = curve_series(records)
    assert panels["triplets"]["active fraction"] == ([1, 10], [1.0, 0.5])
    assert panels["triplets"]["d(query, hardest negative)"] == ([1, 10], [0.5, 0.9])
    assert panels["validation"]["max F1 (global)"] == ([10], [0.6])
    assert panels["validation"]["max F1 image"] == ([10], [0.2])
    assert panels["validation"]["max F1 points"] == ([10], [0.7])
    assert panels["mining"]["refresh"] == ([10], [1.5])
    assert panels["loss"]["loss"] == ([1, 10], [0.4, 0.2])  # the mining row is not a loss


def test_torn_last_line_is_skipped_but_a_bad_middle_line_is_an_error(tmp_path):
    path = tmp_path / "metrics.jsonl"
    _write(path, [{"step": 1, "loss": 0.4}], tail='{"step": 2, "lo')
    assert [r["step"] for r in read_metrics(path)] == [1]
    path.write_text('{"step": 1, "loss": 0.4}\nnot json\n{"step": 3, "loss": 0.1}\n')
    with pytest.raises(DataError, match="line 2"):
        read_metrics(path)


def test_missing_metrics_names_the_file(tmp_path, capsys):
    assert main([str(tmp_path)]) == 2
    assert "metrics.jsonl" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("line", "said"),
    [
        ("[1, 2]", 'line 2 is a JSON list, expected an object with a "step"'),
        ('{"loss": 0.5}', 'line 2 has no numeric "step" (None)'),
        ('{"step": "ten", "loss": 0.5}', "line 2 has no numeric \"step\" ('ten')"),
    ],
)
def test_a_record_that_is_not_a_step_names_the_file_and_line(tmp_path, capsys, line, said):
    path = tmp_path / "metrics.jsonl"
    # Even as the last line: it is whole JSON, not a line torn by a killed run.
    path.write_text('{"step": 1, "loss": 0.4}\n' + line + "\n")
    assert main([str(tmp_path)]) == 2
    assert capsys.readouterr().err == f"error: {path}: {said}\n"
    assert not (tmp_path / "training_curves.png").exists()


def test_out_folder_is_made_and_a_bad_extension_names_the_supported_ones(tmp_path, capsys):
    _write(tmp_path / "metrics.jsonl", [{"step": 1, "loss": 0.4}, {"step": 2, "loss": 0.3}])
    nested = tmp_path / "plots" / "new" / "curves.svg"
    assert main([str(tmp_path), "--out", str(nested)]) == 0
    assert nested.read_text().lstrip().startswith("<?xml")
    assert [p.name for p in nested.parent.iterdir()] == ["curves.svg"]  # no partial file left
    for out, given in ((tmp_path / "x.xyz", "extension .xyz"), (tmp_path / "x", "no extension")):
        assert main([str(tmp_path), "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"error: --out {out}: {given}, expected one of .png, .pdf, .svg")
        assert err.count("\n") == 1 and not out.exists()
    assert main([str(tmp_path), "--out", str(tmp_path / "plots")]) == 2
    assert "plots: is a folder, expected a file" in capsys.readouterr().err


def test_a_resumed_log_refuses_a_damaged_line_and_leaves_the_file(tmp_path):
    """MetricsLog rewrites metrics.jsonl on resume: a line that is no record (it used to
    crash on `r.get`, or vanish from the file) stops it, naming the line, file unchanged."""
    from lcpr_jax.train.metrics_log import MetricsLog

    path = tmp_path / "metrics.jsonl"
    text = '{"step": 1, "loss": 0.4}\n[1, 2]\n{"step": 3, "loss": 0.1}\n'
    path.write_text(text)
    with pytest.raises(DataError, match="line 2 is a JSON list"):
        MetricsLog(tmp_path, resume_step=3, tensorboard=False)
    assert path.read_text() == text
    path.write_text('{"step": 1, "loss": 0.4}\n{"step": 3, "lo')  # a run killed mid-write
    log = MetricsLog(tmp_path, resume_step=3, tensorboard=False)
    log.write(4, {"loss": 0.05})
    log.close()
    assert [r["step"] for r in read_metrics(path)] == [1, 4]
