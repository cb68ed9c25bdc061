"""The eval section's numbers are checked before anything is embedded: one sentence naming
the key for a value that used to stop with a traceback or score a table of zeros."""

from __future__ import annotations

import pytest

from lcpr_jax.config_file import load_config
from lcpr_jax.errors import ConfigError
from lcpr_jax.retrieval.eval_settings import check_eval_settings, check_loop_length
from tests.conftest import REPO_ROOT

RECIPES = ["default.py", "default.py:tiny", "cross_scene.py", "kitti.py", "kitti_bev.py"]
BAD = [
    ("min_gap", -5, "eval.min_gap=-5: expected 0 or more"),
    ("d_pos", 0.0, "eval.d_pos=0.0: expected a radius in metres above 0"),
    ("d_pos", float("nan"), "eval.d_pos=nan"),
    ("batch_size", 0, "eval.batch_size=0: expected 1 or more"),
    ("verify_top_k", -1, "eval.verify_top_k=-1"),
    (
        "verify_fitness",
        1.5,
        "eval.verify_fitness=1.5: expected a share of matched points in [0, 1]",
    ),
    ("verify_voxel", 0.0, "eval.verify_voxel=0.0: expected a voxel size in metres above 0"),
    ("verify_stop_fitness", -0.5, "eval.verify_stop_fitness=-0.5"),
    ("verify_max_sc_distance", -1.0, "eval.verify_max_sc_distance=-1.0"),
    ("verify_translation_weight", -1.0, "eval.verify_translation_weight=-1.0"),
    ("verify_min_constraint", -1.0, "eval.verify_min_constraint=-1.0"),
    ("sequence_length", -2, "eval.sequence_length=-2"),
    ("whiten_power", 0.5, "eval.whiten_power=0.5: expected an eigenvalue power in [-1, 0]"),
    ("whiten_dims", -3, "eval.whiten_dims=-3"),
    ("point_draws", 0, "eval.point_draws"),
]


@pytest.mark.parametrize("recipe", RECIPES)
def test_the_recipes_pass(recipe):
    path, _, variant = recipe.partition(":")
    check_eval_settings(load_config(str(REPO_ROOT / "configs" / path), variant).eval)


@pytest.mark.parametrize("key, value, words", BAD, ids=[f"{k}={v}" for k, v, _ in BAD])
def test_a_bad_value_is_one_sentence_naming_it(key, value, words):
    e = load_config(str(REPO_ROOT / "configs" / "default.py"), "tiny").eval
    e[key] = value
    with pytest.raises(ConfigError) as caught:
        check_eval_settings(e)
    assert words in str(caught.value) and "\n" not in str(caught.value)


def test_keys_an_older_run_lacks_are_skipped():
    e = load_config(str(REPO_ROOT / "configs" / "default.py"), "").eval
    for key in ("verify_voxel", "verify_stop_fitness", "whiten_dims", "point_draws"):
        del e[key]
    check_eval_settings(e)


def test_a_min_gap_as_long_as_the_sequence_is_named():
    check_loop_length("01", 120, 119)
    with pytest.raises(ConfigError, match=r"eval.min_gap=120: sequence '01' has 120 frames"):
        check_loop_length("01", 120, 120)
