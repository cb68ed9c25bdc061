"""model.branch_weighting="equal": every branch counts the same in the global descriptor."""

import numpy as np
import torch

from tests.models.torch_helpers import t, torch_net

TOL = dict(rtol=1e-5, atol=1e-5)


def _equal_global(tiny_net, branches):
    _, model, variables, _, _ = tiny_net
    # The equal weighting normalises each branch itself, so the (already unit) branch
    # descriptors stand in for the raw ones: no second forward to compile.
    equal = model.clone(branch_weighting="equal")
    return np.asarray(equal.apply(variables, branches, method="global_descriptor"))


def test_equal_weighting_matches_torch(tiny_net, tiny_branches):
    cfg, _, variables, images, points = tiny_net
    cfg = cfg.copy_and_resolve_references()
    cfg.model.branch_weighting = "equal"
    with torch.no_grad():
        expected = torch_net(cfg.model, variables).eval()(t(images), t(points)).numpy()
    np.testing.assert_allclose(_equal_global(tiny_net, tiny_branches), expected, **TOL)


def test_the_global_similarity_is_the_mean_of_the_branch_similarities(
    tiny_net, tiny_forward, tiny_branches
):
    _, learned = tiny_forward
    equal = _equal_global(tiny_net, tiny_branches)
    mean_of_branches = np.mean([b @ b.T for b in tiny_branches.values()], axis=0)
    np.testing.assert_allclose(equal @ equal.T, mean_of_branches, **TOL)
    # the paper's weighting is not that mean with these weights: the branches' raw scales
    # differ, so the option changes the descriptor
    assert not np.allclose(learned @ learned.T, mean_of_branches, atol=1e-3)
