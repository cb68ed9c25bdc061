"""Which config an evaluation of a trained run uses: the run's network, the command line's
eval section, and the model keys no parameter depends on."""

import pytest

from configs.default import get_config
from lcpr_jax.evaluation.plan import model_keys_given, resolve_config
from lcpr_jax.evaluation.report import markdown_table
from lcpr_jax.runs.config_store import write_config


def test_branch_weighting_is_taken_from_the_command_line_and_nothing_else(tmp_path):
    write_config(tmp_path, get_config("tiny"))
    cli = get_config("tiny")
    cli.model.branch_weighting = "equal"
    cli.model.token_dim = 32
    args = ["--config.model.branch_weighting=equal", "--config.model.token_dim=32"]
    used, ignored = model_keys_given(args)
    assert (used, ignored) == (["branch_weighting"], ["token_dim"])
    config = resolve_config(cli, tmp_path, cli_given=True, model_keys=used)
    assert config.model.branch_weighting == "equal"
    assert config.model.token_dim == 64  # the trained run's
    assert resolve_config(cli, tmp_path, cli_given=True).model.branch_weighting == "learned"
    with pytest.raises(ValueError, match="token_dim"):
        resolve_config(cli, tmp_path, cli_given=True, model_keys=["token_dim"])


def test_a_run_saved_without_the_key_takes_it_too(tmp_path):
    old = get_config("tiny")
    del old.model["branch_weighting"]
    write_config(tmp_path, old)
    cli = get_config("tiny")
    cli.model.branch_weighting = "equal"
    config = resolve_config(cli, tmp_path, cli_given=True, model_keys=["branch_weighting"])
    assert config.model.branch_weighting == "equal"


@pytest.mark.parametrize("weighting, said", [("equal", True), ("learned", False)])
def test_the_report_says_when_the_branches_weigh_equally(weighting, said):
    results = {"sequences": ["02"], "methods": {}, "branch_weighting": weighting}
    assert ("weigh equally" in markdown_table(results)) is said
