"""lcpr_jax.config_file: `path[:variant]` specs as the command lines spell them."""

import pytest

from lcpr_jax.config_file import load_config, split_spec
from lcpr_jax.errors import ConfigError
from tests.conftest import REPO_ROOT


def test_spec_names_the_file_and_the_variant():
    assert split_spec("configs/default.py:tiny", REPO_ROOT) == (
        REPO_ROOT / "configs" / "default.py",
        "tiny",
    )
    assert split_spec("configs/default.py", REPO_ROOT)[1] == ""
    assert load_config("configs/default.py:tiny", root=REPO_ROOT).data.num_points == 1024
    # An explicit variant wins over the spec's (cross-scene extra rows keep only the file).
    config = load_config("configs/kitti.py:tiny", "tiny+lidar_only", root=REPO_ROOT)
    assert tuple(config.model.branches) == ("points",) and config.data.format == "kitti"


def test_a_missing_file_is_named():
    with pytest.raises(ConfigError, match=r"config file .*configs/nope.py: not found"):
        load_config("configs/nope.py:tiny", root=REPO_ROOT)
