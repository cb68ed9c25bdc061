"""Damaged caches: a truncated, retyped, reshaped or NaN-holding array, a damaged or foreign
meta.json, a half-written folder. Opening names the file; prepare rebuilds it to what a
clean run makes; the valid cache of another sequence beside it stays byte for byte."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from hypothesis import strategies as st

from lcpr_jax.data.cache import ARRAYS, META, SequenceCache
from lcpr_jax.data.prepare import PROGRESS, prepare_sequence
from lcpr_jax.data.readers import read_sequence
from tests.data.fixtures import write_kitti_sequence
from tests.data.fuzz.damage import BUDGETS, damaged_bytes, read_or_named_error, run

SIZE, POINTS, FRAMES = (4, 6), 16, 5
FILES = [f"{name}.npy" for name in ARRAYS] + [META]


def _snapshot(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@st.composite
def cache_damage(draw):
    """(kind, file, how) of one damage to a finished cache folder."""
    kind = draw(
        st.sampled_from(["bytes", "bytes", "dtype", "shape", "nan", "meta", "half", "missing"])
    )
    file = draw(st.sampled_from(FILES if kind in ("bytes", "missing") else FILES[:4]))
    return kind, file, draw(st.data())


def _apply(folder, kind, file, data):
    path = folder / file
    if kind == "bytes":
        path.write_bytes(data.draw(damaged_bytes(path.read_bytes())))
    elif kind == "missing":
        path.unlink()
    elif kind in ("dtype", "shape", "nan"):
        arr = np.load(path)
        if kind == "dtype":
            arr = arr.astype(data.draw(st.sampled_from(["<f2", "<f4", "<f8", "<i8", "|u1"])))
        elif kind == "shape":
            arr = data.draw(
                st.sampled_from([arr[:-1], arr[..., :1], arr[None], arr.reshape(-1), arr[:0]])
            )
        elif arr.dtype.kind == "f":
            arr = arr.copy()
            arr.reshape(-1)[data.draw(st.integers(0, arr.size - 1))] = data.draw(
                st.sampled_from([np.nan, np.inf, -np.inf])
            )
        np.save(path, arr)
    elif kind == "meta":
        meta = json.loads((folder / META).read_text())
        key = data.draw(st.sampled_from(["num_points", "image_size", "num_frames", "fingerprint"]))
        meta[key] = data.draw(st.sampled_from([0, 7, [2, 3], "other", None]))
        (folder / META).write_text(json.dumps(meta))
    elif kind == "half":  # a prepare that stopped: meta.json gone, maybe a progress record
        (folder / META).unlink()
        if data.draw(st.booleans()):
            (folder / PROGRESS).write_bytes(data.draw(st.binary(max_size=40)))
        path.write_bytes(path.read_bytes()[: data.draw(st.integers(0, path.stat().st_size))])


@pytest.mark.parametrize("budget", BUDGETS)
def test_damaged_cache_is_named_or_rebuilt(tmp_path, budget):
    for name in ("00", "01"):
        write_kitti_sequence(tmp_path, name, FRAMES, image_hw=(8, 10), num_points=30)
    seqs = {name: read_sequence("kitti", tmp_path, name) for name in ("00", "01")}
    caches = {
        name: prepare_sequence(seq, tmp_path / "cache", SIZE, POINTS, progress=False)
        for name, seq in seqs.items()
    }
    victim, beside = caches["00"].path, caches["01"].path
    clean = tmp_path / "clean"
    shutil.copytree(victim, clean)
    want = {name: np.load(clean / f"{name}.npy") for name in ARRAYS}
    beside_bytes = _snapshot(beside)

    def check(example):
        kind, file, data = example
        shutil.rmtree(victim)
        shutil.copytree(clean, victim)
        _apply(victim, kind, file, data)

        opened = read_or_named_error(lambda: SequenceCache.open(victim), victim / file, victim.name)
        if opened is not None:
            assert len(opened) == FRAMES
            assert opened.images.shape == (FRAMES, *SIZE, 3) and opened.images.dtype == np.uint8
            assert opened.points.shape == (FRAMES, POINTS, 3) and opened.points.dtype == np.float32
            np.testing.assert_array_equal(opened.positions, want["positions"])
            np.testing.assert_array_equal(opened.timestamps, want["timestamps"])
            if kind != "bytes":
                for name in ARRAYS:
                    np.testing.assert_array_equal(getattr(opened, name), want[name])
            del opened

        rebuilt = read_or_named_error(
            lambda: prepare_sequence(seqs["00"], tmp_path / "cache", SIZE, POINTS, progress=False),
            victim / file,
            victim.name,
        )
        assert rebuilt is not None, "prepare must rebuild a damaged cache, not give up"
        for name in ARRAYS:
            got = getattr(rebuilt, name)
            # Bytes overwritten inside a finished array's data are not detected (no checksum
            # is kept); every structural damage is, and is rebuilt to the clean cache.
            if kind == "bytes" and file != META and got.shape == want[name].shape:
                continue
            np.testing.assert_array_equal(got, want[name])
        assert _snapshot(beside) == beside_bytes

    run(budget, cache_damage(), check)
