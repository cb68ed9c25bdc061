"""`errors.replace_entries`: a finished output swapped over an earlier one, and put back
whole when a rename fails half-way (bev_lift --overwrite and the weight average use it)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from lcpr_jax import errors
from lcpr_jax.errors import OutputError, replace_entries


def _contents(folder: Path) -> dict[str, str]:
    return {p.name: p.read_text() for p in sorted(folder.iterdir())}


@pytest.fixture
def folders(tmp_path):
    built, out, aside = tmp_path / "built", tmp_path / "out", tmp_path / "aside"
    for folder in (built, out, aside):
        folder.mkdir()
    for name in ("index.json", "a", "b"):
        (out / name).write_text(f"old {name}")
        (built / name).write_text(f"new {name}")
    (out / "notes.txt").write_text("the user's")  # not among the names: untouched
    return built, out, aside


def test_entries_replaced_in_order(folders, monkeypatch):
    built, out, aside = folders
    renames = []
    real = os.rename
    monkeypatch.setattr(errors.os, "rename", lambda a, b: (renames.append((a, b)), real(a, b)))
    replace_entries(built, out, aside, ["index.json", "a", "b"], "weight average")
    assert _contents(out) == {
        "a": "new a",
        "b": "new b",
        "index.json": "new index.json",
        "notes.txt": "the user's",
    }
    assert _contents(aside) == {"a": "old a", "b": "old b", "index.json": "old index.json"}
    moved_in = [Path(b).name for a, b in renames if Path(b).parent == out]
    assert [Path(a).name for a, _ in renames[:3]] == ["index.json", "a", "b"]  # index out first
    assert moved_in == ["b", "a", "index.json"]  # and in last


def test_a_failed_rename_puts_everything_back(folders, monkeypatch):
    built, out, aside = folders
    before_out, before_built = _contents(out), _contents(built)
    real = os.rename

    def rename(source, target):
        if Path(source) == built / "a":  # the second entry to move in
            raise OSError(28, "No space left on device")
        real(source, target)

    monkeypatch.setattr(errors.os, "rename", rename)
    with pytest.raises(
        OutputError, match=r"weight average .*out: cannot replace its files \(No space"
    ):
        replace_entries(built, out, aside, ["index.json", "a", "b"], "weight average")
    assert _contents(out) == before_out
    assert _contents(built) == before_built
    assert list(aside.iterdir()) == []
