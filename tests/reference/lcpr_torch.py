"""A compact PyTorch reference of LCPRNet (test-only), computed the plain way.

Module and attribute names mirror the Linen parameter tree, so `convert.py`
can load a Linen variables dict by path. Layout is channels-last like the JAX
code; BatchNorm normalises the last axis over all others.
"""

import math

import torch
import torch.nn.functional as F
from torch import nn

LN_EPS = 1e-6
BN_EPS = 1e-5
# BatchNorm momentum in Flax's convention (model.bn_momentum); torch's is 1 - this.
BN_MOMENTUM = 0.9


class BatchNormLast(nn.BatchNorm1d):
    """BatchNorm over the last axis of `[..., C]` (statistics over every other axis)."""

    def __init__(self, num_features, bn_momentum=BN_MOMENTUM):
        super().__init__(num_features, eps=BN_EPS, momentum=1.0 - bn_momentum)

    def forward(self, x):
        shape = x.shape
        return super().forward(x.reshape(-1, shape[-1])).reshape(shape)


def farthest_point_sample(xyz, num_samples, start_index=0):
    """`[B, N, 3]` -> int64 `[B, S]`, the same rule as lcpr_jax.ops (first index wins ties)."""
    b, n, _ = xyz.shape
    dev = xyz.device  # the reference also runs on a GPU (bench/device_check.py)
    idx = torch.zeros(b, num_samples, dtype=torch.long, device=dev)
    min_dist = torch.full((b, n), float("inf"), device=dev)
    last = torch.full((b,), start_index, dtype=torch.long, device=dev)
    idx[:, 0] = last
    rows = torch.arange(b, device=dev)
    for i in range(1, num_samples):
        d = xyz - xyz[rows, last][:, None, :]
        dist = (d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) + d[..., 2] * d[..., 2]
        min_dist = torch.minimum(min_dist, dist)
        last = torch.argmax(min_dist, dim=1)
        idx[:, i] = last
    return idx


def knn(queries, xyz, k):
    """`[B, S, 3]`, `[B, N, 3]` -> int64 `[B, S, k]` (as a set; the max over k ignores order)."""
    # Per coordinate, x, y, z summed in this order (as lcpr_jax.ops); no [B, S, N, 3] temporary.
    dist = None
    for c in range(3):
        d = queries[:, :, None, c] - xyz[:, None, :, c]
        dist = d * d if dist is None else dist + d * d
    return torch.topk(dist, k, dim=-1, largest=False).indices


def gather(values, idx):
    """`[B, N, C]`, `[B, ...]` -> `[B, ..., C]`."""
    b = values.shape[0]
    flat = idx.reshape(b, -1)
    out = torch.gather(values, 1, flat[..., None].expand(-1, -1, values.shape[-1]))
    return out.reshape(*idx.shape, values.shape[-1])


class ConvPatchEmbed(nn.Module):
    def __init__(self, channels, patch_size, token_dim, bn_momentum=BN_MOMENTUM):
        super().__init__()
        self.patch_size = patch_size
        for i, cin in enumerate((3, channels, channels)):
            stride = 2 if i == 0 else 1
            self.add_module(f"conv{i}", nn.Conv2d(cin, channels, 3, stride, 1, bias=False))
            self.add_module(
                f"bn{i}", nn.BatchNorm2d(channels, eps=BN_EPS, momentum=1.0 - bn_momentum)
            )
        self.proj = nn.Linear(patch_size * patch_size * channels, token_dim)

    def forward(self, images):
        x = images.permute(0, 3, 1, 2)
        for i in range(3):
            x = F.relu(getattr(self, f"bn{i}")(getattr(self, f"conv{i}")(x)))
        x = x.permute(0, 2, 3, 1)
        b, h, w, c = x.shape
        p = self.patch_size
        x = x.reshape(b, h // p, p, w // p, p, c).permute(0, 1, 3, 2, 4, 5)
        return self.proj(x.reshape(b, (h // p) * (w // p), p * p * c))


class SelfAttention(nn.Module):
    def __init__(self, dim, num_heads):
        super().__init__()
        self.num_heads = num_heads
        self.query, self.value, self.out = (nn.Linear(dim, dim) for _ in range(3))
        self.key = nn.Linear(dim, dim, bias=False)

    def forward(self, x):
        return self.out(attend(self.query(x), self.key(x), self.value(x), self.num_heads))


def attend(q, k, v, num_heads):
    """`[B, T, D]`, `[B, S, D]`, `[B, S, D]` -> `[B, T, D]`, softmax(q k^T / sqrt(d)) v per head."""
    b, t, d = q.shape
    split = lambda x: x.reshape(b, x.shape[1], num_heads, d // num_heads).transpose(1, 2)  # noqa: E731
    out = F.scaled_dot_product_attention(split(q), split(k), split(v))
    return out.transpose(1, 2).reshape(b, t, d)


class Mlp(nn.Module):
    def __init__(self, din, hidden, dout):
        super().__init__()
        self.fc1 = nn.Linear(din, hidden)
        self.fc2 = nn.Linear(hidden, dout)

    def forward(self, x):
        return self.fc2(F.gelu(self.fc1(x)))


class EncoderLayer(nn.Module):
    def __init__(self, dim, num_heads, mlp_ratio):
        super().__init__()
        self.ln1 = nn.LayerNorm(dim, eps=LN_EPS)
        self.attn = SelfAttention(dim, num_heads)
        self.ln2 = nn.LayerNorm(dim, eps=LN_EPS)
        self.mlp = Mlp(dim, mlp_ratio * dim, dim)

    def forward(self, x):
        x = x + self.attn(self.ln1(x))
        return x + self.mlp(self.ln2(x))


class TransformerEncoder(nn.Module):
    def __init__(self, dim, num_heads, depth, mlp_ratio):
        super().__init__()
        self.depth = depth
        for i in range(depth):
            self.add_module(f"layer{i}", EncoderLayer(dim, num_heads, mlp_ratio))
        self.ln_out = nn.LayerNorm(dim, eps=LN_EPS)

    def forward(self, x):
        for i in range(self.depth):
            x = getattr(self, f"layer{i}")(x)
        return self.ln_out(x)


class SampleAndGroup(nn.Module):
    """The plain way: build `[f_q - f_s; p_q - p_s]` for every neighbour, then the MLPs."""

    def __init__(self, in_dim, num_centres, k, dims, start_index, bn_momentum=BN_MOMENTUM):
        super().__init__()
        self.num_centres, self.k, self.start_index, self.n = num_centres, k, start_index, len(dims)
        for i, dim in enumerate(dims):
            self.add_module(f"fc{i}", nn.Linear(in_dim + 3 if i == 0 else dims[i - 1], dim, False))
            self.add_module(f"bn{i}", BatchNormLast(dim, bn_momentum))

    def forward(self, xyz, f):
        centre_idx = farthest_point_sample(xyz, self.num_centres, self.start_index)
        centres = gather(xyz, centre_idx)
        nbr = knn(centres, xyz, self.k)
        rel_f = gather(f, nbr) - gather(f, centre_idx)[:, :, None, :]
        rel_p = gather(xyz, nbr) - centres[:, :, None, :]
        h = torch.cat([rel_f, rel_p], dim=-1)
        for i in range(self.n):
            h = F.relu(getattr(self, f"bn{i}")(getattr(self, f"fc{i}")(h)))
        return centres, h.max(dim=2).values


class PointEmbed(nn.Module):
    def __init__(
        self, mlp_dims, num_centres, k, stage_dims, token_dim, start_index, bn_momentum=BN_MOMENTUM
    ):
        super().__init__()
        self.n_mlp, self.n_stage = len(mlp_dims), len(stage_dims)
        din = 3
        for i, dim in enumerate(mlp_dims):
            self.add_module(f"mlp{i}", nn.Linear(din, dim, bias=False))
            self.add_module(f"bn{i}", BatchNormLast(dim, bn_momentum))
            din = dim
        for s, (num, dims) in enumerate(zip(num_centres, stage_dims, strict=True)):
            self.add_module(
                f"stage{s}", SampleAndGroup(din, num, k, dims, start_index, bn_momentum)
            )
            din = dims[-1]
        self.pos = nn.Linear(3, token_dim)

    def forward(self, points):
        f = points
        for i in range(self.n_mlp):
            f = F.relu(getattr(self, f"bn{i}")(getattr(self, f"mlp{i}")(f)))
        xyz = points
        for s in range(self.n_stage):
            xyz, f = getattr(self, f"stage{s}")(xyz, f)
        return f + self.pos(xyz), xyz


class CrossAttention(nn.Module):
    def __init__(self, dim, num_heads):
        super().__init__()
        self.num_heads = num_heads
        self.qk, self.value, self.out = (nn.Linear(dim, dim) for _ in range(3))

    def forward(self, x, other):
        return self.out(attend(self.qk(x), self.qk(other), self.value(other), self.num_heads))


class InteractionBlock(nn.Module):
    def __init__(self, dim, num_heads, mlp_ratio):
        super().__init__()
        self.cross_attn = CrossAttention(dim, num_heads)
        self.fc1 = nn.Linear(2 * dim, mlp_ratio * dim)
        self.fc2 = nn.Linear(mlp_ratio * dim, dim)

    def forward(self, x, other):
        h = torch.cat([self.cross_attn(x, other), x], dim=-1)
        return x + self.fc2(F.gelu(self.fc1(h)))


class SequenceInteraction(nn.Module):
    def __init__(self, dim, num_heads, mlp_ratio):
        super().__init__()
        self.image_to_points = InteractionBlock(dim, num_heads, mlp_ratio)
        self.points_to_image = InteractionBlock(dim, num_heads, mlp_ratio)

    def forward(self, image_tokens, point_tokens):
        return (
            self.image_to_points(image_tokens, point_tokens),
            self.points_to_image(point_tokens, image_tokens),
        )


class IRFFN(nn.Module):
    def __init__(self, dim, expansion, kernel_size=3, bn_momentum=BN_MOMENTUM):
        super().__init__()
        hidden = expansion * dim
        self.fc1 = nn.Linear(dim, hidden)
        self.dwconv = nn.Conv1d(
            hidden, hidden, kernel_size, padding=kernel_size // 2, groups=hidden
        )
        self.fc2 = nn.Linear(hidden, dim, bias=False)
        self.bn1, self.bn2, self.bn3 = (
            BatchNormLast(hidden, bn_momentum),
            BatchNormLast(hidden, bn_momentum),
            BatchNormLast(dim, bn_momentum),
        )

    def forward(self, x):
        h = self.bn1(F.gelu(self.fc1(x)))
        conv = self.dwconv(h.transpose(1, 2)).transpose(1, 2)
        h = self.bn2(F.gelu(h + conv))
        return x + self.bn3(self.fc2(h))


class NeXtVLAD(nn.Module):
    def __init__(self, dim, expansion, groups, clusters, output_dim, bn_momentum=BN_MOMENTUM):
        super().__init__()
        wide = expansion * dim
        self.g, self.k, self.sub = groups, clusters, wide // groups
        self.expand = nn.Linear(dim, wide)
        self.group_attention = nn.Linear(wide, groups)
        self.cluster_logits = nn.Linear(wide, groups * clusters, bias=False)
        self.bn_logits = BatchNormLast(groups * clusters, bn_momentum)
        self.centres = nn.Parameter(torch.zeros(self.sub, clusters))
        self.bn_vlad = BatchNormLast(self.sub * clusters, bn_momentum)
        self.reduce = nn.Linear(self.sub * clusters, output_dim, bias=False)
        self.bn_out = BatchNormLast(output_dim, bn_momentum)
        self.gate = nn.Linear(output_dim, output_dim, bias=False)
        self.bn_gate = BatchNormLast(output_dim, bn_momentum)

    def forward(self, x):
        b, t, _ = x.shape
        x = self.expand(x)
        attention = torch.sigmoid(self.group_attention(x))
        logits = self.bn_logits(self.cluster_logits(x)).reshape(b, t, self.g, self.k)
        assign = torch.softmax(logits, dim=-1) * attention[..., None]
        xg = x.reshape(b, t, self.g, self.sub)
        vlad = torch.einsum("btgk,btgd->bdk", assign, xg)
        vlad = vlad - assign.sum(dim=(1, 2))[:, None, :] * self.centres
        vlad = F.normalize(vlad, dim=1).reshape(b, self.sub * self.k)
        out = self.bn_out(self.reduce(self.bn_vlad(vlad)))
        return out * torch.sigmoid(self.bn_gate(self.gate(out)))


class LCPRNet(nn.Module):
    """Same fields as lcpr_jax.models.LCPRNet (dropout is not modelled: parity runs at 0)."""

    def __init__(self, c):
        super().__init__()
        self.branches = tuple(c["branches"])
        self.branch_weighting = c.get("branch_weighting", "learned")
        self.interaction, self.fusion_stage = c["interaction"], c["fusion_stage"]
        d, bn_momentum = c["token_dim"], c["bn_momentum"]
        enc = lambda: TransformerEncoder(d, c["num_heads"], c["depth"], c["mlp_ratio"])  # noqa: E731
        vlad = lambda: NeXtVLAD(  # noqa: E731
            d,
            c["vlad_expansion"],
            c["vlad_groups"],
            c["vlad_clusters"],
            c["vlad_output_dim"],
            bn_momentum,
        )
        self.use_image = any(b in self.branches for b in ("image", "fusion"))
        self.use_points = any(b in self.branches for b in ("points", "fusion"))
        if self.use_image:
            self.image_embed = ConvPatchEmbed(c["conv_channels"], c["patch_size"], d, bn_momentum)
            self.image_encoder = enc()
        if self.use_points:
            self.point_embed = PointEmbed(
                c["point_mlp_dims"],
                c["num_centres"],
                c["num_neighbours"],
                c["stage_dims"],
                d,
                c["fps_start_index"],
                bn_momentum,
            )
            self.point_encoder = enc()
        if "image" in self.branches:
            self.image_vlad = vlad()
        if "points" in self.branches:
            self.point_vlad = vlad()
        if "fusion" in self.branches:
            if self.interaction:
                self.interaction_stage = SequenceInteraction(d, c["num_heads"], c["mlp_ratio"])
            if self.fusion_stage == "irffn":
                self.fusion = IRFFN(d, c["mlp_ratio"], bn_momentum=bn_momentum)
            self.fusion_vlad = vlad()

    def branch_raw(self, images, points):
        out = {}
        if self.use_image:
            image_tokens = self.image_encoder(self.image_embed(images))
            if "image" in self.branches:
                out["image"] = self.image_vlad(image_tokens)
        if self.use_points:
            point_tokens, centres = self.point_embed(points)
            point_tokens = self.point_encoder(point_tokens)
            if "points" in self.branches:
                out["points"] = self.point_vlad(point_tokens)
        if "fusion" in self.branches:
            angle = torch.atan2(centres[..., 1], centres[..., 0])
            order = torch.argsort(angle, dim=1, stable=True)
            point_seq = gather(point_tokens, order)
            image_seq = image_tokens
            if self.interaction:
                image_seq, point_seq = self.interaction_stage(image_seq, point_seq)
            fused = torch.cat([image_seq, point_seq], dim=1)
            if self.fusion_stage == "irffn":
                fused = self.fusion(fused)
            out["fusion"] = self.fusion_vlad(fused)
        return out

    def branch_descriptors(self, images, points):
        return {k: F.normalize(v, dim=-1) for k, v in self.branch_raw(images, points).items()}

    def forward(self, images, points):
        raw = self.branch_raw(images, points)
        parts = [raw[b] for b in self.branches]
        if self.branch_weighting == "equal":
            parts = [F.normalize(part, dim=-1) for part in parts]
        return F.normalize(torch.cat(parts, dim=-1), dim=-1)


def model_fields(model_config) -> dict:
    """config.model -> the plain dict LCPRNet(torch) takes."""
    keys = (
        "branches conv_channels patch_size token_dim num_heads depth mlp_ratio point_mlp_dims "
        "num_centres num_neighbours stage_dims fps_start_index interaction fusion_stage "
        "vlad_expansion vlad_groups vlad_clusters vlad_output_dim bn_momentum"
    ).split()
    c = {k: model_config[k] for k in keys}
    c["branch_weighting"] = model_config.get("branch_weighting", "learned")
    c["stage_dims"] = tuple(tuple(d) for d in c["stage_dims"])
    return c


assert math  # kept for readers comparing with the attention formula
