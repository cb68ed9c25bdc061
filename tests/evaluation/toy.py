"""A toy Linen module with the network's interface: compiles in a second, frames independent."""

import flax.linen as nn
import jax.numpy as jnp


class ToyNet(nn.Module):
    """`[B, H, W, 3]`, `[B, P, 3]` -> L2-normalised `[B, 8]`; branch_descriptors like LCPRNet."""

    @nn.compact
    def __call__(self, images, points, train=False):
        feats = jnp.concatenate([images.mean(axis=(1, 2)), points.max(axis=1)], axis=-1)
        out = nn.Dense(8)(feats)
        return out / jnp.linalg.norm(out, axis=-1, keepdims=True)

    def branch_descriptors(self, images, points, train=False):
        img = images.mean(axis=(1, 2))
        pts = points.mean(axis=1)
        both = jnp.concatenate([img, pts], axis=-1)
        return {
            name: x / jnp.linalg.norm(x, axis=-1, keepdims=True)
            for name, x in (("image", img), ("points", pts), ("fusion", both))
        }

    def descriptor_of_branches(self, images, points, branches, train=False):
        """LCPRNet's eval.branches descriptor: the named branch descriptors concatenated."""
        parts = self.branch_descriptors(images, points, train)
        out = jnp.concatenate([parts[name] for name in branches], axis=-1)
        return out / jnp.linalg.norm(out, axis=-1, keepdims=True)
