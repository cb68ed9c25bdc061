"""eval.branches: score a trained network with the descriptor of some of its branches.

LCPR trained with its three branches can be scored without one of them, e.g. without the
image branch's third of the descriptor (docs/cross_scene.md, "Two turns"). The network and
its checkpoint stay whole: only the concatenation that makes the global descriptor leaves
the other branches out (LCPRNet.descriptor_of_branches), so the weights of a left-out
branch are not read, where a network built with fewer branches would refuse the
checkpoint's extra modules (runs/checkpoint_fit.py, on purpose: a wrong --workdir).
Set for training, it is also the descriptor training's validation scores. Beside the
network (not in evaluation/) because training checks and uses it too.
"""

from __future__ import annotations

from lcpr_jax.errors import ConfigError


def descriptor_branches(eval_config, model_config, model) -> tuple[str, ...]:
    """The branches eval.branches asks the descriptor of, in the network's order; () for
    the network's own descriptor (unset, or every branch it has). ConfigError naming the
    key when a name is not a branch of this network or the network cannot leave one out."""
    asked = tuple(str(b) for b in eval_config.get("branches", ()) or ())
    if not asked:
        return ()
    own = tuple(str(b) for b in model_config.get("branches", ()) or ())
    name = str(model_config.get("name", "lcpr"))
    if not hasattr(model, "descriptor_of_branches") or len(own) < 2:
        raise ConfigError(
            f"eval.branches={asked!r}: the {name} network has no branches to leave out of its "
            "descriptor (eval.branches is for LCPR trained with several model.branches)"
        )
    unknown = [b for b in asked if b not in own]
    if unknown or len(set(asked)) != len(asked):
        raise ConfigError(
            f"eval.branches={asked!r}: expected distinct names among the network's branches "
            f"{list(own)} (model.branches of the trained run)"
        )
    chosen = tuple(b for b in own if b in asked)
    return () if chosen == own else chosen
