"""A run's saved config.json read back: a key renamed by hand is one sentence naming both
spellings; keys an older or newer release lacks or adds are not mistaken for one."""

from __future__ import annotations

import json

import pytest

from lcpr_jax.config_file import load_config
from lcpr_jax.errors import CheckpointError
from lcpr_jax.runs.config_store import _misspelt_keys, read_config, write_config
from tests.conftest import REPO_ROOT

DEFAULT = load_config(str(REPO_ROOT / "configs" / "default.py"), "").to_dict()
RECIPES = [
    ("default.py", v)
    for v in ("", "tiny", "paper", "lidar_only", "tiny+late_fusion", "netvlad", "pointnetvlad")
] + [
    ("cross_scene.py", ""),
    ("kitti.py", ""),
    ("kitti_bev.py", ""),
    ("nclt.py", ""),
    ("usvinland.py", ""),
    ("campus.py", ""),
]


@pytest.mark.parametrize("recipe, variant", RECIPES)
def test_no_recipe_looks_misspelt(recipe, variant):
    config = load_config(str(REPO_ROOT / "configs" / recipe), variant).to_dict()
    assert _misspelt_keys(json.loads(json.dumps(config)), DEFAULT) == []


def _saved(tmp_path, edit):
    write_config(tmp_path, load_config(str(REPO_ROOT / "configs" / "default.py"), "tiny"))
    path = tmp_path / "config.json"
    raw = json.loads(path.read_text())
    edit(raw)
    path.write_text(json.dumps(raw))
    return path


def test_a_renamed_key_names_both_spellings(tmp_path):
    path = _saved(tmp_path, lambda c: c["model"].update(num_centre=c["model"].pop("num_centres")))
    with pytest.raises(CheckpointError) as caught:
        read_config(tmp_path)
    message = str(caught.value)
    assert str(path) in message and "model.num_centre " in message
    assert "model.num_centres" in message


def test_keys_of_other_releases_are_read(tmp_path):
    """A key a later release added is missing, one it dropped is extra: neither is a typo."""

    def edit(config):
        del config["eval"]["whiten_power_choices"]  # an older run
        config["train"]["retired_setting"] = 1  # a setting since removed

    _saved(tmp_path, edit)
    config = read_config(tmp_path)
    assert "whiten_power_choices" not in config.eval and config.train.retired_setting == 1
