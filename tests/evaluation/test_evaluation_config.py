"""Which config an evaluation of a trained run uses: the run's network, the command line's
eval section, and the model keys no parameter depends on."""

import pytest

from configs.default import get_config
from lcpr_jax.evaluation.plan import model_keys_given, overrides_given, resolve_config
from lcpr_jax.evaluation.report import markdown_table
from lcpr_jax.runs.config_store import write_config


def test_branch_weighting_is_taken_from_the_command_line_and_nothing_else(tmp_path):
    write_config(tmp_path, get_config("tiny"))
    cli = get_config("tiny")
    cli.model.branch_weighting = "equal"
    cli.model.token_dim = 32
    args = ["--config.model.branch_weighting=equal", "--config.model.token_dim=32"]
    used, ignored = model_keys_given(args)
    assert (used, ignored) == (["branch_weighting"], ["model.token_dim"])
    config = resolve_config(cli, tmp_path, model_keys=used)
    assert config.model.branch_weighting == "equal"
    assert config.model.token_dim == 64  # the trained run's
    assert resolve_config(cli, tmp_path).model.branch_weighting == "learned"
    with pytest.raises(ValueError, match="token_dim"):
        resolve_config(cli, tmp_path, model_keys=["token_dim"])


def test_a_run_saved_without_the_key_takes_it_too(tmp_path):
    old = get_config("tiny")
    del old.model["branch_weighting"]
    write_config(tmp_path, old)
    cli = get_config("tiny")
    cli.model.branch_weighting = "equal"
    config = resolve_config(cli, tmp_path, model_keys=["branch_weighting"])
    assert config.model.branch_weighting == "equal"


@pytest.mark.parametrize("weighting, said", [("equal", True), ("learned", False)])
def test_the_report_says_when_the_branches_weigh_equally(weighting, said):
    results = {"sequences": ["02"], "methods": {}, "branch_weighting": weighting}
    assert ("weigh equally" in markdown_table(results)) is said


def test_overrides_change_only_their_keys_of_the_saved_run(tmp_path):
    """`--config.eval.K=V` alone keeps the rest of the run's eval and data sections (a tiny
    run's sequences and draws, not the default variant's)."""
    saved = get_config("tiny")
    saved.data.root = "/data/mine"
    write_config(tmp_path, saved)
    cli = get_config("")  # what evaluate.py's --config defaults to
    cli.eval.verify_top_k = 2
    cli.data.cache_dir = "/fast/cache"
    cli.data.num_points = 4096
    args = ["--config.eval.verify_top_k=2", "--config.data.cache_dir=/fast/cache"]
    args.append("--config.data.num_points=4096")
    config = resolve_config(cli, tmp_path, overrides=overrides_given(args))
    assert config.eval.verify_top_k == 2
    assert tuple(config.eval.sequences) == tuple(saved.eval.sequences)  # the run's own
    assert config.eval.point_draws == saved.eval.point_draws == 1
    assert config.data.cache_dir == "/fast/cache" and config.data.root == "/data/mine"
    assert config.data.num_points == saved.data.num_points  # the network's input: as trained
    assert model_keys_given(args)[1] == ["data.num_points"]  # and said to be ignored
    # A section the saved run lacks (added by a later release) is made for the override.
    del saved.data["range_image"]
    write_config(tmp_path, saved)
    cli.data.range_image.height = 32
    config = resolve_config(cli, tmp_path, overrides=["data.range_image.height"])
    assert config.data.range_image.height == 32
    # A config file named on the command line supplies its whole eval section.
    whole = resolve_config(cli, tmp_path, file_given=True)
    assert whole.eval.point_draws == cli.eval.point_draws == 8
