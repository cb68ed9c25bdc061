"""From loop candidates to pose-graph edges: g2o and CSV files read back to the same poses,
the offline search of a sequence, and LoopDetector.add with verification and sequences."""

import csv

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from configs.default import get_config
from lcpr_jax.data.verify_cache import VerifyScans, downsample_with_normals
from lcpr_jax.errors import DataError
from lcpr_jax.evaluation import pose_graph, verify
from lcpr_jax.evaluation.loop_detector import LoopDetector
from lcpr_jax.evaluation.loops import loops_from_descriptors, main, settings
from lcpr_jax.evaluation.pose_graph import Loop
from tests.evaluation.scenes import seen_from, street_scene
from tests.evaluation.toy import ToyNet


def _random_loops(n=4):
    rng = np.random.default_rng(0)
    loops = []
    for i in range(n):
        T = np.eye(4)
        T[:3, :3] = Rotation.from_rotvec(rng.normal(0, 0.5, 3)).as_matrix()
        T[:3, 3] = rng.normal(0, 3, 3)
        a = rng.normal(size=(6, 6))
        loops.append(Loop(100 + i, i, 0.1 * i, 0.5 + 0.1 * i, T, a @ a.T + 6 * np.eye(6)))
    return loops


def test_g2o_file_parses_back_to_the_same_poses(tmp_path):
    loops = _random_loops()
    path = pose_graph.write_g2o(loops, tmp_path / "loops.g2o")
    assert path.read_text().splitlines()[0].startswith("EDGE_SE3:QUAT 0 100 ")
    edges = pose_graph.read_g2o_edges(path)
    assert [(i, j) for i, j, _, _ in edges] == [(lp.match, lp.query) for lp in loops]
    for (_, _, T, info), loop in zip(edges, loops, strict=True):
        np.testing.assert_allclose(T, loop.T_match_query, atol=1e-7)
        np.testing.assert_allclose(info, pose_graph.g2o_information(loop.information), rtol=1e-7)


def test_information_reordered_and_rotation_scaled_for_quaternions():
    o3d_info = np.diag([1.0, 2.0, 3.0, 10.0, 20.0, 30.0])  # rx ry rz tx ty tz
    np.testing.assert_allclose(
        np.diag(pose_graph.g2o_information(o3d_info)), [10, 20, 30, 4, 8, 12]
    )


def test_csv_rows_and_missing_pose_error(tmp_path):
    loops = _random_loops(2)
    with pose_graph.write_csv(loops, tmp_path / "loops.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["query"]) for r in rows] == [100, 101]
    q = [float(rows[1][k]) for k in ("qx", "qy", "qz", "qw")]
    R = Rotation.from_quat(q).as_matrix()
    np.testing.assert_allclose(R, loops[1].T_match_query[:3, :3], atol=1e-7)
    with pytest.raises(DataError, match="no relative pose"):
        pose_graph.write_g2o([Loop(5, 1, 0.2)], tmp_path / "x.g2o")


def _route():
    """Frames 0-3 on streets 0-3, frames 4-7 back on them, 1 m to the side and turned."""
    revisit = verify.yaw_matrix(np.radians(15.0))
    revisit[:2, 3] = 0.5, 1.0
    poses = [np.eye(4)] * 4 + [revisit] * 4
    clouds = [seen_from(street_scene(i % 4), poses[i], seed=i) for i in range(8)]
    parts = [downsample_with_normals(c, verify.DEFAULT_VOXEL) for c in clouds]
    offsets = np.concatenate([[0], np.cumsum([len(p) for p in parts])]).astype(np.int64)
    scans = VerifyScans(np.concatenate(parts), offsets, np.stack(poses), verify.DEFAULT_VOXEL)
    descs = np.eye(4)[np.arange(8) % 4] + 0.01 * np.arange(8)[:, None]
    # Frame 7 (street 3) looks most like street 0 (frames 0, 4) to the descriptor: only the
    # third candidate, frame 3, is the right place.
    descs[7] = np.eye(4)[0] * 0.9 + np.eye(4)[3] * 0.8
    return clouds, scans, descs.astype(np.float32), revisit


def test_offline_search_keeps_true_loops_with_their_pose(tmp_path):
    _, scans, descs, revisit = _route()
    options = {**settings(get_config().eval), "min_gap": 3, "top_k": 3}
    assert int(np.argmin(np.linalg.norm(descs[:5] - descs[7], axis=1))) in (0, 4)
    loops = loops_from_descriptors(descs, scans, options)
    assert [(lp.query, lp.match) for lp in loops] == [(4, 0), (5, 1), (6, 2), (7, 3)]
    for lp in loops:
        t_err, yaw_err = verify.pose_error(lp.T_match_query, revisit)
        assert t_err < 0.1 and yaw_err < 0.5
        assert lp.fitness >= options["min_fitness"]
    edges = pose_graph.read_g2o_edges(pose_graph.write_g2o(loops, tmp_path / "l.g2o"))
    assert len(edges) == 4


def test_loop_detector_add_returns_verified_loops_and_answers_late_with_sequences():
    clouds, _, descs, revisit = _route()
    config = get_config("tiny")
    det = LoopDetector(ToyNet(), None, config.data, min_gap=3, verify_top_k=3)
    loops = [det.add_descriptor(d, c) for d, c in zip(descs, clouds, strict=True)]
    assert loops[:4] == [None] * 4  # frame 3's only candidate (street 0) is rejected
    assert [(lp.query, lp.match) for lp in loops[4:]] == [(4, 0), (5, 1), (6, 2), (7, 3)]
    assert verify.pose_error(loops[7].T_match_query, revisit)[0] < 0.1
    with pytest.raises(DataError, match="scan"):
        det.add_descriptor(descs[0])

    seq = LoopDetector(ToyNet(), None, config.data, min_gap=3, sequence_length=2)
    answers = [seq.add_descriptor(d) for d in descs]
    assert answers[:4] == [None] * 4
    # Frame 4's answer comes with frame 5: mean of d(4, j) and d(5, j + 1) (or d(5, j - 1)).
    assert answers[5].query == 4 and answers[5].match == 0
    d = np.linalg.norm(descs[:, None] - descs[None], axis=-1)
    assert answers[5].distance == pytest.approx((d[4, 0] + d[5, 1]) / 2, rel=1e-5)
    assert np.isnan(answers[5].fitness) and answers[5].T_match_query is None


def test_cli_reports_a_missing_checkpoint_in_one_sentence(tmp_path, capsys):
    code = main(["--workdir", str(tmp_path / "none"), "--sequence", "02", "--out", "x.g2o"])
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1


def _kitti_run(tmp_path, num_frames: int, **eval_overrides):
    """A tiny run (zero weights) whose eval reads a KITTI-layout sequence 00 of `num_frames`."""
    import jax
    import jax.numpy as jnp

    from lcpr_jax.models import build_model
    from lcpr_jax.runs.checkpoints import Checkpoints
    from lcpr_jax.runs.config_store import write_config
    from lcpr_jax.train.state import create_train_state, init_variables, make_optimizer
    from tests.data.fixtures import write_kitti_sequence
    from tests.train.tiny_data import tiny_config

    root = tmp_path / "data"
    write_kitti_sequence(root, "00", num_frames=num_frames, image_hw=(24, 32))
    config = tiny_config()
    config.data.format, config.data.root = "kitti", str(root)
    config.data.cache_dir = str(tmp_path / "cache")
    config.eval.update(eval_overrides)
    model = build_model(config.model)
    shapes = jax.eval_shape(
        lambda: init_variables(
            model, jax.random.PRNGKey(0), config.data.image_size, config.data.num_points
        )
    )
    variables = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)
    state = create_train_state(model, variables, make_optimizer(config.train, 10))
    workdir = tmp_path / "run"
    write_config(workdir, config)
    ckpts = Checkpoints(workdir, config)
    ckpts.save(1, state.replace(step=jnp.int32(1)), {"data": {"epoch": 0, "batch": 1}}, best=True)
    ckpts.close()
    return workdir


def test_cli_refuses_a_min_gap_the_sequence_is_too_short_for(tmp_path, capsys):
    workdir = _kitti_run(tmp_path, 12, min_gap=50)
    out = tmp_path / "loops.g2o"
    code = main(["--workdir", str(workdir), "--sequence", "00", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("error: eval.min_gap=50: sequence '00' has 12 frames"), err
    assert err.count("\n") == 1 and not out.exists()


def test_cli_notes_that_it_verifies_a_run_with_verification_off(tmp_path, capsys, monkeypatch):
    # Descriptors of the frames without compiling the network: the note is what is tested.
    monkeypatch.setattr(
        "lcpr_jax.embed.embed_sequence",
        lambda model, variables, cache, *args: np.eye(len(cache), dtype=np.float32),
    )
    workdir = _kitti_run(tmp_path, 6, min_gap=2, verify_top_k=0)
    out = tmp_path / "loops.csv"
    argv = ["--workdir", str(workdir), "--sequence", "00", "--out", str(out)]
    assert main([*argv, "--format", "csv", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "eval.verify_top_k=0 (off)" in err and "best candidate all the same" in err, err
    assert out.read_text().startswith("query,match,")
