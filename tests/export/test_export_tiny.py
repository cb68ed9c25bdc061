"""The tiny LCPR model exported by `python -m lcpr_jax.export`: files, model.json, parity."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from lcpr_jax.errors import DataError
from lcpr_jax.export import load
from lcpr_jax.export.__main__ import main
from lcpr_jax.runs.config_store import config_fingerprint
from tests.export.conftest import STEP
from tests.export.frames import generated_frames, kitti_frames, network_inputs
from tests.export.parity import TOLERANCE, exported_differences, model_descriptors


def test_export_writes_the_three_files_and_model_json(tiny_export):
    out, config = tiny_export.out, tiny_export.config
    assert {p.name for p in out.iterdir()} >= {
        "descriptor.jaxexport",
        "descriptor.onnx",
        "model.json",
    }
    card = json.loads((out / "model.json").read_text())
    assert card["checkpoint"]["step"] == STEP and card["checkpoint"]["which"] == "best"
    assert card["config_fingerprint"] == config_fingerprint(config)
    assert card["inputs"][0]["shape"] == ["b", 48, 128, 3]
    assert card["inputs"][1]["shape"] == ["b", 1024, 3]
    assert card["descriptor_dim"] == 96 and card["point_scale"] == 50.0
    assert card["preprocessing"]["points"]["seed"] == 0
    assert card["files"]["onnx"]["opset"] == 21
    assert card["files"]["jax"]["platforms"] == ["cpu", "cuda"]
    assert set(card["files"]["onnx"]["rewritten_for_export"]) == {
        "farthest_point_sample",
        "knn_indices",
        "azimuth_order",
    }


def test_generated_frames_match_the_trained_model_at_batch_1_and_16(tiny_export):
    inputs = network_inputs(tiny_export.config, generated_frames(16))
    want = model_descriptors(tiny_export.config, tiny_export.variables, inputs)
    diffs = exported_differences(tiny_export.out, inputs, want)
    assert max(diffs.values()) < TOLERANCE, diffs


def test_real_kitti_frames_match_the_trained_model(tiny_export, shared_data):
    frames = generated_frames(8) + kitti_frames(8)
    inputs = network_inputs(tiny_export.config, frames)
    want = model_descriptors(tiny_export.config, tiny_export.variables, inputs)
    diffs = exported_differences(tiny_export.out, inputs, want)
    assert max(diffs.values()) < TOLERANCE, diffs


@pytest.mark.slow
def test_jaxexport_runs_without_the_model_code(tiny_export, tmp_path):
    """The .jaxexport alone, in a Python where lcpr_jax, flax and ml_collections cannot load."""
    inputs = network_inputs(tiny_export.config, generated_frames(2, seed=3))
    np.savez(tmp_path / "in.npz", images=inputs[0], points=inputs[1])
    artefact = str(tiny_export.out / "descriptor.jaxexport")
    code = _BLOCKER.format(names=("lcpr_jax", "flax", "ml_collections", "configs")) + (
        "import jax, numpy as np\n"
        f"exp = jax.export.deserialize(bytearray(open({artefact!r}, 'rb').read()))\n"
        f"a = np.load({str(tmp_path / 'in.npz')!r})\n"
        f"np.save({str(tmp_path / 'out.npy')!r}, np.asarray(exp.call(a['images'], a['points'])))\n"
    )
    subprocess.run([sys.executable, "-I", "-c", code], check=True, timeout=300)
    want = model_descriptors(tiny_export.config, tiny_export.variables, inputs)
    assert np.abs(np.load(tmp_path / "out.npy") - want).max() < TOLERANCE


def test_onnx_runs_without_jax_from_raw_frames(tiny_export, tmp_path):
    """tests/export/standalone_client.py, where jax, jaxlib, flax and lcpr_jax cannot be
    imported, preprocesses raw frames by model.json and gets the trained model's descriptors."""
    frames = generated_frames(4, seed=5)
    np.savez(
        tmp_path / "frames.npz",
        **{f"image_{i}": im for i, (im, _) in enumerate(frames)},
        **{f"scan_{i}": sc for i, (_, sc) in enumerate(frames)},
    )
    client = _CLIENT
    code = _BLOCKER.format(names=("jax", "jaxlib", "flax", "lcpr_jax", "ml_collections")) + (
        "import runpy, sys\n"
        f"sys.argv = ['client', {str(tiny_export.out)!r}, {str(tmp_path / 'frames.npz')!r}, "
        f"{str(tmp_path / 'out.npy')!r}]\n"
        f"runpy.run_path({str(client)!r}, run_name='__main__')\n"
        "assert not any(m.split('.')[0] in BLOCKED for m in sys.modules), 'blocked module'\n"
    )
    subprocess.run([sys.executable, "-I", "-c", code], check=True, timeout=300)
    inputs = network_inputs(tiny_export.config, frames)
    want = model_descriptors(tiny_export.config, tiny_export.variables, inputs)
    assert np.abs(np.load(tmp_path / "out.npy") - want).max() < TOLERANCE


def test_a_file_that_is_not_an_export_is_one_sentence(tmp_path):
    (tmp_path / "descriptor.jaxexport").write_bytes(b"not flatbuffers")
    with pytest.raises(DataError, match="not a jax.export artefact"):
        load(tmp_path)
    with pytest.raises(DataError, match="cannot be read"):
        load(tmp_path / "missing.jaxexport")


def test_cli_without_a_checkpoint_says_so(tmp_path, capsys):
    assert main(["--workdir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "no checkpoint found" in err and "Traceback" not in err


def _bad_run(evaluated_run, tmp_path, **changes):
    """A copy of evaluated_run with `changes` made to its eval/results.json ("whitening"
    given a dict: the keys of that entry to drop)."""
    workdir = tmp_path / "run"
    shutil.copytree(evaluated_run, workdir)
    file = workdir / "eval" / "results.json"
    results = json.loads(file.read_text())
    for key, value in changes.items():
        if key == "whitening":
            results[key] = {k: v for k, v in results[key].items() if k not in value}
        else:
            results[key] = value
    file.write_text(json.dumps(results))
    return workdir


def _refused(capsys, workdir, *args, words=()):
    """Runs the command line into tmp out; asserts rc 2, one `error:` sentence holding
    `words` and that nothing was written."""
    out = workdir.parent / "out"
    code = main(["--workdir", str(workdir), "--out", str(out), "--formats", "jax", *args])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    for word in words:
        assert word in err, err
    assert not out.exists()
    return err


@pytest.mark.parametrize(
    "changes, words",
    [
        ({"whitening": ["file"]}, ['"whitening" names no "file"']),
        ({"point_draws": "abc"}, ["\"point_draws\" is 'abc'", "integer >= 1"]),
        ({"point_draws": 0}, ['"point_draws" is 0']),
        ({"branch_weighting": "bogus"}, ["\"branch_weighting\" is 'bogus'", "'equal'"]),
        ({"descriptor_branches": ["imgae"]}, ["\"descriptor_branches\" is ['imgae']", "'points'"]),
    ],
)
def test_a_bad_value_of_results_json_names_the_file_and_key(
    evaluated_run, tmp_path, capsys, changes, words
):
    workdir = _bad_run(evaluated_run, tmp_path, **changes)
    _refused(capsys, workdir, words=[str(workdir / "eval" / "results.json"), *words])


def test_a_truncated_whitening_is_named_and_not_copied(evaluated_run, tmp_path, capsys):
    workdir = _bad_run(evaluated_run, tmp_path)
    whitening = workdir / "eval" / "whitening.npz"
    whitening.write_bytes(whitening.read_bytes()[:200])
    _refused(capsys, workdir, words=[f"whitening file {whitening}: unreadable"])


@pytest.mark.parametrize("inside", ["eval", ".", "best", "checkpoints/sub"])
def test_an_out_the_export_reads_from_is_refused(evaluated_run, tmp_path, capsys, inside):
    workdir = _bad_run(evaluated_run, tmp_path)
    before = {p: p.read_bytes() for p in workdir.rglob("*") if p.is_file()}
    out = workdir / inside
    code = main(["--workdir", str(workdir), "--out", str(out), "--formats", "jax"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith(f"error: --out {out}: ") and err.count("\n") == 1, err
    assert {p: p.read_bytes() for p in workdir.rglob("*") if p.is_file()} == before


def test_bad_formats_are_one_sentence_before_anything_is_restored_or_written(evaluated_run):
    """A subprocess: stderr must hold nothing but the sentence (no Orbax notes of a restore)."""
    result = subprocess.run(
        [sys.executable, "-m", "lcpr_jax.export", "--workdir", str(evaluated_run)]
        + ["--formats", "bogus"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2
    assert result.stderr.splitlines() == [
        "error: export formats ['bogus']: expected a subset of ['jax', 'onnx']"
    ]
    assert not (evaluated_run / "export").exists()


def test_an_export_says_nothing_but_what_it_wrote(evaluated_run, tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "lcpr_jax.export", "--workdir", str(evaluated_run)]
        + ["--out", str(tmp_path / "out"), "--formats", "jax"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert result.stderr.splitlines() == [
        f"exported step {STEP} of {evaluated_run} to {tmp_path / 'out'}: ['jax']"
    ]
    assert (tmp_path / "out" / "whitening.npz").read_bytes() == (
        evaluated_run / "eval" / "whitening.npz"
    ).read_bytes()


_CLIENT = __import__("pathlib").Path(__file__).with_name("standalone_client.py")
# Makes `import X` fail for the named top-level packages (they are installed in this venv).
_BLOCKER = """
import importlib.abc, sys
BLOCKED = {names!r}
class _Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in BLOCKED:
            raise ImportError('blocked for this test: ' + name)
sys.meta_path.insert(0, _Block())
"""
