"""Raw test frames (generated and real KITTI), a config's variables with non-trivial
BatchNorm statistics, and the network inputs of the frames."""

from __future__ import annotations

import jax
import numpy as np

from configs.default import get_config
from lcpr_jax.data.images import read_image
from lcpr_jax.data.preprocess import RESAMPLE_SEED, model_inputs, resample_points, resize_image
from lcpr_jax.data.scans import read_kitti_bin
from lcpr_jax.models import build_model
from lcpr_jax.train.state import init_variables
from tests.conftest import SHARED_DATA

KITTI_SCANS = sorted((SHARED_DATA / "kitti" / "00" / "velodyne").glob("*.bin"))
KITTI_IMAGE = SHARED_DATA / "kitti" / "object" / "training" / "image_2" / "000000.png"


def generated_frames(count: int, seed: int = 0):
    """`count` (uint8 image [120, 400, 3], scan [n, 4] metres) of a street-like scene: a
    ground plane, box walls at random offsets and noise, so FPS and kNN see real structure."""
    rng = np.random.default_rng(seed)
    frames = []
    for _ in range(count):
        n = int(rng.integers(3000, 6000))
        ground = np.c_[rng.uniform(-40, 40, (n, 2)), rng.normal(-1.7, 0.02, n)]
        walls = np.c_[
            rng.uniform(-40, 40, n // 2),
            rng.choice([-8.0, 9.0], n // 2) + rng.normal(0, 0.05, n // 2),
            rng.uniform(-1.7, 4.0, n // 2),
        ]
        scan = np.r_[ground, walls].astype(np.float32)
        scan = np.c_[scan, rng.uniform(0, 1, len(scan))].astype(np.float32)
        image = rng.integers(0, 256, (120, 400, 3), dtype=np.uint8)
        frames.append((image, scan))
    return frames


def kitti_frames(count: int):
    """`count` real KITTI frames (scans of sequence 00 in turn, the one sample camera image)."""
    image = read_image(KITTI_IMAGE)
    return [(image, read_kitti_bin(KITTI_SCANS[i % len(KITTI_SCANS)])) for i in range(count)]


def network_inputs(config, frames):
    """The frames preprocessed as the online detector does: float32 images, points (+ none)."""
    d = config.data
    images = np.stack([resize_image(img, tuple(d.image_size)) for img, _ in frames])
    points = np.stack(
        [
            resample_points(
                scan,
                d.num_points,
                np.random.default_rng(RESAMPLE_SEED),
                max_range=d.get("max_range", 0.0),
                ground_normalise=d.get("ground_normalise", False),
            )
            for _, scan in frames
        ]
    )
    return model_inputs(images, points, d.point_scale)


def variables_for(config, seed: int = 0):
    """Initialised variables with random BatchNorm statistics (init's 0 / 1 would make
    every BatchNorm the identity and hide a wrong export of it)."""
    model = build_model(config.model)
    variables = init_variables(
        model, jax.random.PRNGKey(seed), config.data.image_size, config.data.num_points
    )
    rng = np.random.default_rng(seed)

    def perturb(path, x):
        x = np.asarray(x)
        if path[-1].key == "var":
            return rng.uniform(0.5, 2.0, x.shape).astype(x.dtype)
        return (x + rng.normal(0, 0.1, x.shape)).astype(x.dtype)

    stats = jax.tree_util.tree_map_with_path(perturb, variables.get("batch_stats", {}))
    return {**variables, "batch_stats": stats}


def config_for(variant: str):
    return get_config(variant)
