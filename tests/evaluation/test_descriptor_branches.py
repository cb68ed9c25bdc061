"""eval.branches: the checked choice, evaluate()'s primary row, the tables' line."""

import jax
import numpy as np
import pytest

from configs.default import get_config
from lcpr_jax.errors import ConfigError
from lcpr_jax.evaluation.run import evaluate
from lcpr_jax.models import build_model
from lcpr_jax.models.descriptor_branches import descriptor_branches
from lcpr_jax.retrieval import metrics
from tests.evaluation.test_run import _init_frame, _save_best, _tiny_cache
from tests.evaluation.toy import ToyNet


def _eval(branches):
    e = get_config("tiny").eval
    e.branches = branches
    return e


def test_the_choice_is_checked_against_the_trained_network():
    config = get_config("tiny")
    model = build_model(config.model)
    assert descriptor_branches(_eval(()), config.model, model) == ()
    # The network's order, whatever the order asked; every branch is its own descriptor.
    assert descriptor_branches(_eval(("fusion", "points")), config.model, model) == (
        "points",
        "fusion",
    )
    assert descriptor_branches(_eval(("fusion", "image", "points")), config.model, model) == ()
    with pytest.raises(ConfigError, match=r"eval.branches=\('point',\).*'points'"):
        descriptor_branches(_eval(("point",)), config.model, model)
    with pytest.raises(ConfigError, match="distinct"):
        descriptor_branches(_eval(("points", "points")), config.model, model)
    one = get_config("tiny+lidar_only")
    with pytest.raises(ConfigError, match="no branches to leave out"):
        descriptor_branches(_eval(("points",)), one.model, build_model(one.model))
    late = get_config("tiny+late_fusion")
    with pytest.raises(ConfigError, match="late_fusion network has no branches"):
        descriptor_branches(_eval(("points",)), late.model, build_model(late.model))


def test_the_primary_row_scores_the_descriptor_of_those_branches(tmp_path):
    config = get_config("tiny")
    config.eval.min_gap = 8
    config.eval.branches = ("points", "fusion")
    cache = _tiny_cache(tmp_path, config)
    model = ToyNet()
    variables = model.init(jax.random.key(1), *_init_frame(config))
    workdir = tmp_path / "run"
    _save_best(workdir, config, variables)
    kwargs = dict(caches={"01": cache}, scan_context=False, progress=False, model=model)
    results = evaluate(config, workdir, "best", **kwargs)
    images, points = np.asarray(cache.images, np.float32), np.asarray(cache.points, np.float32)
    pair = ("points", "fusion")
    desc = np.asarray(model.apply(variables, images, points, pair, method="descriptor_of_branches"))
    e = config.eval
    expected = metrics.loop_closure_pr(desc, np.asarray(cache.positions), e.d_pos, e.min_gap)
    got = results["methods"]["LCPR"]["01"]
    assert got["max_f1"] == pytest.approx(expected.max_f1, abs=1e-6)
    assert results["descriptor_branches"] == ["points", "fusion"]
    assert "points + fusion branches alone (eval.branches)" in results["table"]
    # The branch rows stay those of every branch the network has.
    assert "LCPR image branch" in results["methods"]
    config.eval.branches = ()
    own = evaluate(config, workdir, "best", **kwargs)
    assert own["descriptor_branches"] == [] and "eval.branches" not in own["table"]
    assert own["methods"]["LCPR"]["01"] != got


def test_a_misspelt_branch_fails_before_the_checkpoint_is_read(tmp_path):
    config = get_config("tiny")
    config.eval.branches = ("imgae",)
    with pytest.raises(ConfigError, match="eval.branches"):
        evaluate(config, tmp_path / "no-run", "best", progress=False)
