"""`train.init_from`: a new run's weights started from another run's, module by module.

The modules are the model's top-level ones (`image_embed`, `point_encoder`, `fusion_vlad`,
...). Each one the other run has with the same shapes is copied, parameters and BatchNorm
statistics both; the rest keep their fresh initialisation. So an image branch trained on
its own (`image_only`, a minute a few hundred steps on a CPU) can start LCPR's, the way a
backbone pretrained elsewhere would. Only the weights come over: the optimiser, the step
and the data position start anew.
"""

from __future__ import annotations

import sys
from pathlib import Path

import jax

from lcpr_jax.errors import ConfigError


def _shapes(tree) -> object:
    return jax.tree.map(lambda a: tuple(a.shape), tree)


def load_init_from(spec: str) -> dict:
    """The variables of `spec`: a training workdir (its best checkpoint) or one step folder
    such as runs/x/best/200. CheckpointError when they cannot be read."""
    from lcpr_jax.runs.checkpoints import load_variables

    step_folder = Path(spec).name.isdigit()
    return load_variables(spec, spec if step_folder else "best")[1]


def warm_start(variables: dict, source: dict, spec: str) -> tuple[dict, list[str]]:
    """`variables` with every top-level module of `source` whose shapes match copied in;
    (the new variables, the copied modules' names). ConfigError when a module of the same
    name has other shapes (another size of the network) or none is shared."""
    copied, out = [], {}
    for collection, modules in variables.items():
        theirs = source.get(collection, {})
        new = dict(modules)
        for name, tree in modules.items():
            if name not in theirs:
                continue
            if _shapes(tree) != _shapes(theirs[name]):
                raise ConfigError(
                    f"train.init_from={spec}: its {collection} {name!r} has other shapes than "
                    "this model's, expected a run of the same network size (model.* sizes "
                    "and data.image_size / num_points as here)"
                )
            new[name] = theirs[name]
            if collection == "params":
                copied.append(name)
        out[collection] = new
    if not copied:
        raise ConfigError(
            f"train.init_from={spec}: shares no module with this model (it has "
            f"{', '.join(sorted(source.get('params', {}))) or 'no params'}; this model "
            f"{', '.join(sorted(variables.get('params', {})))})"
        )
    return out, copied


def describe(spec: str, copied: list[str], variables: dict) -> None:
    fresh = sorted(set(variables.get("params", {})) - set(copied))
    print(
        f"train.init_from {spec}: copied {', '.join(copied)}; freshly initialised: "
        f"{', '.join(fresh) or 'none'}",
        file=sys.stderr,
    )
