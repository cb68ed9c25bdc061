"""The config variants of configs/default.py."""

import pytest

from configs import default

CONFIG = default


def test_paper_sizes_match_design():
    c = CONFIG.get_config("paper")
    assert tuple(c.data.image_size) == (96, 320)
    assert c.data.num_points == 8192
    assert c.model.token_dim == 256
    assert c.model.vlad_clusters == 64
    assert tuple(c.model.num_centres) == (512, 256)
    assert c.train.optimizer == "sgd" and c.train.momentum == 0.5
    assert c.train.learning_rate == 1e-4 and c.train.weight_decay == 5e-4
    assert c.train.batch_size == 16 and c.train.margin == 0.5


@pytest.mark.parametrize(
    "variant, field, expected",
    [
        ("image_only", "branches", ("image",)),
        ("lidar_only", "branches", ("points",)),
        ("fusion_only", "branches", ("fusion",)),
        ("concat", "branches", ("image", "points")),
        ("points_fusion", "branches", ("points", "fusion")),
        ("paper+no_interaction", "interaction", False),
        ("tiny+concat_fusion", "fusion_stage", "concat"),
    ],
)
def test_ablation_variants_override_the_model(variant, field, expected):
    value = CONFIG.get_config(variant).model[field]
    assert (tuple(value) if isinstance(value, (list, tuple)) else value) == expected


def test_combined_variant_keeps_size():
    c = CONFIG.get_config("tiny+lidar_only")
    assert c.data.num_points == CONFIG.get_config("tiny").data.num_points
    assert tuple(c.model.branches) == ("points",)


@pytest.mark.parametrize("variant", ["papr", "tiny+paper", "paper+nonsense"])
def test_unknown_variant_is_an_error_naming_it(variant):
    with pytest.raises(ValueError, match="variant"):
        CONFIG.get_config(variant)


@pytest.mark.parametrize("recipe", ["default:paper", "kitti", "nclt", "usvinland", "campus"])
def test_paper_recipes_train_as_the_paper(recipe):
    # The paper (PyTorch): triplet loss on (query, positive, negative) tuples, PyTorch's
    # default BatchNorm momentum (0.1, Flax 0.9) and initialisation.
    import importlib

    name, _, variant = recipe.partition(":")
    c = importlib.import_module(f"configs.{name}").get_config(variant)
    assert c.train.loss == "triplet" and c.data.num_negatives == 1
    assert c.model.init == "torch" and c.model.bn_momentum == 0.9


def test_demo_default_keeps_its_cpu_recipe():
    c = CONFIG.get_config("")
    assert c.model.bn_momentum == 0.9 and c.model.init == "flax"
    assert c.data.num_negatives == 2 and c.train.loss == "batch_hard"


def test_every_size_trains_and_validates_on_sequences_it_generates():
    """A size that lists its own synthetic towns must train and validate on them only."""
    from configs import default

    for size in default.SIZES:
        d = default.get_config(size).data
        towns = {str(spec[0]) for spec in d.synthetic_sequences}
        assert set(d.train_sequences) <= towns, (size, d.train_sequences)
        assert set(d.val_sequences) <= towns, (size, d.val_sequences)


def test_whitening_defaults_per_recipe():
    from configs import kitti_bev

    # Chosen on each recipe's validation sequences (README): softer on the synthetic demo,
    # full on the real KITTI geometry; off at the tiny size (tests and smoke runs).
    assert CONFIG.get_config("").eval.whiten_power == -0.25
    assert CONFIG.get_config("tiny").eval.whiten_power == 0.0
    assert kitti_bev.get_config("lidar_only").eval.whiten_power == -0.5


def test_recipes_average_point_draws_except_the_smoke_size():
    from configs import cross_scene, kitti_bev

    assert kitti_bev.get_config("lidar_only").eval.point_draws == 8
    assert kitti_bev.get_config("tiny+lidar_only").eval.point_draws == 1
    assert CONFIG.get_config("").eval.point_draws == 8  # chosen on the demo's town 01
    assert CONFIG.get_config("tiny").eval.point_draws == 1
    assert cross_scene.get_config("").eval.point_draws == 8  # chosen on its validation towns
    assert cross_scene.get_config("tiny").eval.point_draws == 1


def test_kitti_bev_long_is_the_target_run():
    from configs import kitti_bev

    short, long = kitti_bev.get_config("lidar_only"), kitti_bev.get_config("lidar_only+long")
    assert (short.train.max_steps, long.train.max_steps) == (500, 3900)
    assert (long.model.vlad_output_dim, long.data.d_neg) == (256, 10.0)
    assert long.train.keep_checkpoints >= 3  # the last ones are averaged (runs/average.py)
    assert tuple(long.model.branches) == ("points",) and long.variant == "lidar_only+long"
