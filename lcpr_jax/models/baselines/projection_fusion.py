"""The `projection_fusion` baseline (MMDF style, explicit alignment): each point takes the
image feature at the pixel it projects to; points outside the camera's view get zeros."""

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from lcpr_jax.models.baselines.image_cnn import ImageCNN
from lcpr_jax.models.baselines.netvlad import NetVLAD
from lcpr_jax.models.baselines.pointnetvlad import SharedMLP
from lcpr_jax.models.baselines.pooling import l2_normalize

# KITTI odometry sequence 00: P2 (rectified cam0 -> image_2 pixels), Tr (velodyne -> cam0),
# row-major 3x4 as in calib.txt, and the image size (H, W) they refer to.
KITTI_P2 = (
    7.188560e02, 0.0, 6.071928e02, 4.538225e01,
    0.0, 7.188560e02, 1.852157e02, -1.130887e-01,
    0.0, 0.0, 1.0, 3.779761e-03,
)  # fmt: skip
KITTI_TR = (
    4.276802385584e-04, -9.999672484946e-01, -8.084491683471e-03, -1.198459927713e-02,
    -7.210626507563e-03, 8.081198471645e-03, -9.999413164504e-01, -5.403984729748e-02,
    9.999738645903e-01, 4.859485810390e-04, -7.206933692422e-03, -2.921968648686e-01,
)  # fmt: skip
KITTI_IMAGE_SIZE = (376, 1241)


def project_to_image(points: jax.Array, projection, lidar_to_camera, image_size):
    """Pixel coordinates of LiDAR points through a pinhole calibration.

    Args:
      points: float32 `[B, N, 3]` metres in the LiDAR frame.
      projection: 12 numbers, the 3x4 camera matrix (row-major, as KITTI's P2).
      lidar_to_camera: 12 numbers, the 3x4 rigid transform LiDAR -> camera (KITTI's Tr).
      image_size: (H, W) of the image the calibration refers to.
    Returns:
      (uv float32 `[B, N, 2]` pixel (column, row) in that image, visible bool `[B, N]`:
      in front of the camera and inside the image).
    """
    p = jnp.asarray(np.asarray(projection, np.float32).reshape(3, 4))
    tr = np.eye(4, dtype=np.float32)
    tr[:3] = np.asarray(lidar_to_camera, np.float32).reshape(3, 4)
    full = p @ jnp.asarray(tr)  # [3, 4]
    cam = jnp.einsum("ij,bnj->bni", full[:, :3], points) + full[:, 3]
    depth = cam[..., 2]
    in_front = depth > 1e-3
    uv = cam[..., :2] / jnp.where(in_front, depth, 1.0)[..., None]
    height, width = image_size
    inside = (uv[..., 0] >= 0) & (uv[..., 0] < width) & (uv[..., 1] >= 0) & (uv[..., 1] < height)
    return uv, in_front & inside


def sample_image_features(features: jax.Array, uv: jax.Array, visible: jax.Array, image_size):
    """Bilinear sample of a feature map at calibration-image pixels; zeros where not visible.

    Args:
      features: float32 `[B, h, w, C]` (the whole calibration image, resized).
      uv: float32 `[B, N, 2]` pixel (column, row) in the `image_size` (H, W) image.
      visible: bool `[B, N]`.
    Returns:
      float32 `[B, N, C]`.
    """
    b, h, w, c = features.shape
    height, width = image_size
    # Pixel centres line up: feature cell j covers image columns [j, j+1) * width / w.
    x = jnp.clip(uv[..., 0] * (w / width) - 0.5, 0.0, w - 1.0)
    y = jnp.clip(uv[..., 1] * (h / height) - 0.5, 0.0, h - 1.0)
    x0 = jnp.clip(jnp.floor(x), 0, max(w - 2, 0)).astype(jnp.int32)
    y0 = jnp.clip(jnp.floor(y), 0, max(h - 2, 0)).astype(jnp.int32)
    x1 = jnp.minimum(x0 + 1, w - 1)
    y1 = jnp.minimum(y0 + 1, h - 1)
    fx = (x - x0)[..., None]
    fy = (y - y0)[..., None]
    flat = features.reshape(b, h * w, c)

    def at(yi, xi):
        return jnp.take_along_axis(flat, (yi * w + xi)[..., None], axis=1)

    out = (
        at(y0, x0) * (1 - fx) * (1 - fy)
        + at(y0, x1) * fx * (1 - fy)
        + at(y1, x0) * (1 - fx) * fy
        + at(y1, x1) * fx * fy
    )
    return jnp.where(visible[..., None], out, 0.0)


class ProjectionFusion(nn.Module):
    """Per-point PointNet features concatenated with the image feature each point projects
    to (zeros outside the camera's view), a shared MLP over the fused points, NetVLAD.

    Same call as LCPR: `(images [B, H, W, 3], points [B, N, 3] / point_scale, train)` ->
    float32 `[B, output_dim]`, L2-normalised. The images are the whole calibration image
    resized (not cropped), so `image_size` scales pixels to the feature map.

    Attributes:
      projection, lidar_to_camera, image_size: the calibration (KITTI 00 by default;
        set them from the data's calib.txt).
    """

    point_scale: float = 50.0
    projection: Sequence[float] = KITTI_P2
    lidar_to_camera: Sequence[float] = KITTI_TR
    image_size: Sequence[int] = KITTI_IMAGE_SIZE
    stem_dim: int = 64
    image_stage_dims: Sequence[int] = (64, 128)
    blocks_per_stage: int = 2
    image_dim: int = 64
    point_mlp_dims: Sequence[int] = (64, 64)
    fused_dims: Sequence[int] = (128, 256)
    num_clusters: int = 64
    output_dim: int = 256
    axis_name: str | None = None
    bn_momentum: float = 0.9  # BatchNorm running statistics, Flax convention
    init_scheme: str = "flax"  # lcpr_jax.models.init

    inputs = ("images", "points")  # models/inputs.py: the arrays the forward reads

    def __call__(self, images: jax.Array, points: jax.Array, train: bool = False) -> jax.Array:
        return self.branch_descriptors(images, points, train)["fusion"]

    @nn.compact
    def branch_descriptors(self, images, points, train: bool = False) -> dict:
        """{"fusion": float32 `[B, output_dim]`}, L2-normalised."""
        fields = dict(bn_momentum=self.bn_momentum, init_scheme=self.init_scheme)
        fmap = ImageCNN(
            self.stem_dim,
            tuple(self.image_stage_dims),
            self.blocks_per_stage,
            self.image_dim,
            self.axis_name,
            self.bn_momentum,
            self.init_scheme,
            name="image_cnn",
        )(images, train)
        uv, visible = project_to_image(
            points * self.point_scale, self.projection, self.lidar_to_camera, self.image_size
        )
        pixel = sample_image_features(fmap, uv, visible, self.image_size)
        pfeat = SharedMLP(
            tuple(self.point_mlp_dims), axis_name=self.axis_name, name="point_mlp", **fields
        )(points, train)
        fused = jnp.concatenate([pfeat, pixel], axis=-1)
        fused = SharedMLP(
            tuple(self.fused_dims),
            last_relu=False,
            axis_name=self.axis_name,
            name="fused_mlp",
            **fields,
        )(fused, train)
        desc = NetVLAD(
            self.num_clusters, self.output_dim, axis_name=self.axis_name, name="vlad", **fields
        )(fused, train)
        return {"fusion": l2_normalize(desc)}
