"""LCPRNet.descriptor_of_branches (eval.branches): a trained network scored without a branch."""

import jax
import numpy as np

TOL = dict(rtol=1e-5, atol=1e-5)


def _descriptor_of(tiny_net, branches):
    _, model, variables, images, points = tiny_net
    fn = jax.jit(lambda v, i, p: model.apply(v, i, p, branches, method="descriptor_of_branches"))
    with jax.default_matmul_precision("highest"):
        return np.asarray(fn(variables, images, points))


def test_it_is_the_descriptor_of_a_network_built_with_those_branches(tiny_net):
    """Points + fusion from the three-branch weights equals the points + fusion network
    given the same weights less the image NeXtVLAD: what the README's re-score claims."""
    _, model, variables, images, points = tiny_net
    smaller = model.clone(branches=("points", "fusion"))
    pruned = {c: {m: v for m, v in t.items() if m != "image_vlad"} for c, t in variables.items()}
    with jax.default_matmul_precision("highest"):
        expected = np.asarray(jax.jit(smaller.apply)(pruned, images, points))
    got = _descriptor_of(tiny_net, ("points", "fusion"))
    assert got.shape == expected.shape == (4, 2 * model.vlad_output_dim)
    np.testing.assert_allclose(got, expected, **TOL)


def test_every_branch_gives_the_networks_own_descriptor(tiny_net, tiny_forward):
    _, full = tiny_forward
    np.testing.assert_allclose(_descriptor_of(tiny_net, ("image", "points", "fusion")), full, **TOL)
