"""Parameter initialisation schemes for Dense and Conv layers (`model.init`).

"flax": Flax's defaults (lecun normal kernels, zero biases).
"torch": PyTorch's defaults for nn.Linear and nn.Conv*d, which the paper's authors ran:
kaiming_uniform(a=sqrt(5)) kernels, i.e. U(-1/sqrt(fan_in), 1/sqrt(fan_in)), and biases
from the same U(+-1/sqrt(fan_in)). fan_in is the inputs one output sees: `in_features`
for Dense, `in_channels / groups * kh * kw` for Conv. Flax's bias initialiser only sees
the bias shape, so the caller passes fan_in.

`training_fields(config.model)` gives every model its `bn_momentum` and `init_scheme`.
"""

import jax
import jax.numpy as jnp

from lcpr_jax.errors import ConfigError

INIT_SCHEMES = ("flax", "torch")


def uniform_bound(bound: float):
    """An initialiser drawing U(-bound, bound) for any shape."""

    def init(key, shape, dtype=jnp.float32):
        return jax.random.uniform(key, shape, dtype, -bound, bound)

    return init


def layer_init(scheme: str, fan_in: int) -> dict:
    """kernel_init / bias_init keyword arguments for a Dense or Conv with `fan_in` inputs
    per output under `scheme`; {} for "flax" (the layer keeps Flax's defaults)."""
    if scheme == "flax":
        return {}
    if scheme == "torch":
        bound = 1.0 / float(fan_in) ** 0.5
        return dict(kernel_init=uniform_bound(bound), bias_init=uniform_bound(bound))
    raise ConfigError(f"model.init={scheme!r}: expected one of {list(INIT_SCHEMES)}")


def check_scheme(scheme: str) -> str:
    """`scheme` if it names an INIT_SCHEMES entry; else ConfigError naming model.init."""
    if scheme not in INIT_SCHEMES:
        raise ConfigError(f"model.init={scheme!r}: expected one of {list(INIT_SCHEMES)}")
    return scheme


def training_fields(model_config) -> dict:
    """The fields every model takes from config.model besides its sizes: `bn_momentum`
    (BatchNorm running statistics, Flax convention: 0.9 = PyTorch's momentum 0.1) and
    `init_scheme` (model.init). Configs saved before these keys existed get 0.99 / "flax",
    what those runs used."""
    momentum = float(model_config.get("bn_momentum", 0.99))
    if not 0.0 <= momentum < 1.0:
        raise ConfigError(
            f"model.bn_momentum={momentum}: expected a Flax momentum in [0, 1) "
            "(the weight of the old running statistics; PyTorch's 0.1 is Flax's 0.9)"
        )
    return dict(
        bn_momentum=momentum, init_scheme=check_scheme(str(model_config.get("init", "flax")))
    )
