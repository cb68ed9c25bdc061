"""LCPR configurations: the demo default, `paper` and `tiny` sizes, and the ablations.

Train the demo default on the synthetic world (generated on first use):
  python train.py --config configs/default.py --workdir runs/demo
Paper sizes (docs/DESIGN.md section 1), e.g. on a KITTI copy:
  python train.py --config configs/default.py:paper --workdir runs/kitti \
      --config.data.format=kitti --config.data.root=/data/kitti/dataset
Variants are chosen after a colon and may be combined with '+':
  configs/default.py:tiny, configs/default.py:paper+lidar_only
Ablations (paper Tables IV and V): image_only, lidar_only, fusion_only, concat,
no_interaction, concat_fusion; not in the paper: points_fusion.
Baselines (paper Tables I-III), sized as their papers at `paper`, small otherwise:
netvlad, pointnetvlad, overlap_transformer, late_fusion, projection_fusion, e.g.
  configs/default.py:paper+pointnetvlad, configs/default.py:tiny+late_fusion
"""

import ml_collections

SIZES = ("", "paper", "tiny")
ABLATIONS = {
    # Table IV: which branches make up the global descriptor.
    "image_only": dict(branches=("image",)),
    "lidar_only": dict(branches=("points",)),
    "fusion_only": dict(branches=("fusion",)),
    # Image + points branches concatenated, without any fusion branch.
    "concat": dict(branches=("image", "points")),
    # Not in the paper: the points and fusion branches, without the image branch's third of
    # the descriptor (the fusion branch still reads the image; docs/cross_scene.md, "Two turns").
    "points_fusion": dict(branches=("points", "fusion")),
    # Table V: parts of the External Transformer switched off.
    "no_interaction": dict(interaction=False),
    "concat_fusion": dict(fusion_stage="concat"),
}


# Baselines (issue 8): model.name and the constructor fields of its module
# (lcpr_jax/models/baselines), per size; "" is the demo default.
_VGG16 = ((64, 64), (128, 128), (256, 256, 256), (512, 512, 512), (512, 512, 512))
BASELINES = {
    "netvlad": {
        "paper": dict(widths=_VGG16, num_clusters=64, output_dim=256),
        "": dict(
            widths=((16, 16), (32, 32), (64, 64, 64), (128, 128, 128), (128, 128, 128)),
            num_clusters=16,
            output_dim=64,
        ),
        "tiny": dict(widths=((8,), (16,), (16,), (32,), (32,)), num_clusters=8, output_dim=32),
    },
    "pointnetvlad": {
        "paper": dict(
            mlp_dims=(64, 64, 64, 128, 1024),
            tnet_dims=(64, 128, 1024, 512, 256),
            num_clusters=64,
            output_dim=256,
        ),
        "": dict(
            mlp_dims=(32, 32, 32, 64, 256),
            tnet_dims=(32, 64, 256, 128, 64),
            num_clusters=16,
            output_dim=64,
        ),
        "tiny": dict(
            mlp_dims=(16, 16, 16, 32, 64),
            tnet_dims=(16, 32, 64, 32, 16),
            num_clusters=8,
            output_dim=32,
        ),
    },
    "overlap_transformer": {
        "paper": dict(
            height=64,
            width=900,
            max_range=50.0,
            conv_dims=(16, 16, 32, 64, 64, 128, 128),
            conv_kernels=(5, 5, 3, 3, 3, 3, 1),
            conv_strides=(1, 2, 2, 2, 2, 2, 2),
            token_dim=256,
            num_heads=4,
            mlp_dim=1024,
            vlad_input_dim=1024,
            num_clusters=64,
            output_dim=256,
        ),
        "": dict(
            height=32,
            width=360,
            max_range=50.0,
            conv_dims=(16, 16, 32, 32, 64, 64),
            conv_kernels=(5, 3, 3, 3, 3, 1),
            conv_strides=(1, 2, 2, 2, 2, 2),
            token_dim=64,
            num_heads=4,
            mlp_dim=128,
            vlad_input_dim=128,
            num_clusters=16,
            output_dim=64,
        ),
        "tiny": dict(
            height=16,
            width=90,
            max_range=50.0,
            conv_dims=(8, 16, 16, 32, 32),
            conv_kernels=(5, 3, 3, 3, 1),
            conv_strides=(1, 2, 2, 2, 2),
            token_dim=32,
            num_heads=2,
            mlp_dim=64,
            vlad_input_dim=64,
            num_clusters=8,
            output_dim=32,
        ),
    },
    "late_fusion": {
        "paper": dict(
            stem_dim=64,
            image_stage_dims=(64, 128, 256),
            blocks_per_stage=2,
            image_dim=128,
            point_mlp_dims=(64, 64),
            num_centres=(512, 256),
            num_neighbours=32,
            stage_dims=((128, 128), (256, 256)),
            token_dim=256,
            point_dim=256,
        ),
        "": dict(
            stem_dim=16,
            image_stage_dims=(16, 32, 64),
            blocks_per_stage=1,
            image_dim=32,
            point_mlp_dims=(32, 32),
            num_centres=(256, 128),
            num_neighbours=16,
            stage_dims=((64, 64), (64, 64)),
            token_dim=64,
            point_dim=64,
        ),
        "tiny": dict(
            stem_dim=8,
            image_stage_dims=(8, 16),
            blocks_per_stage=1,
            image_dim=16,
            point_mlp_dims=(16, 16),
            num_centres=(64, 32),
            num_neighbours=8,
            stage_dims=((32, 32), (64, 64)),
            token_dim=64,
            point_dim=32,
        ),
    },
    "projection_fusion": {
        "paper": dict(
            stem_dim=64,
            image_stage_dims=(64, 128),
            blocks_per_stage=2,
            image_dim=64,
            point_mlp_dims=(64, 64),
            fused_dims=(128, 256),
            num_clusters=64,
            output_dim=256,
        ),
        "": dict(
            stem_dim=16,
            image_stage_dims=(16, 32),
            blocks_per_stage=1,
            image_dim=32,
            point_mlp_dims=(32, 32),
            fused_dims=(64, 64),
            num_clusters=16,
            output_dim=64,
        ),
        "tiny": dict(
            stem_dim=8,
            image_stage_dims=(8, 16),
            blocks_per_stage=1,
            image_dim=16,
            point_mlp_dims=(16, 16),
            fused_dims=(32, 32),
            num_clusters=8,
            output_dim=32,
        ),
    },
}
# What each baseline's `branch_descriptors` returns (evaluation adds a row per branch).
_BASELINE_BRANCHES = {
    "netvlad": ("image",),
    "pointnetvlad": ("points",),
    "overlap_transformer": ("points",),
    "late_fusion": ("image", "points"),
    "projection_fusion": ("fusion",),
}
# Baselines that undo data.point_scale inside the network (range image, camera projection).
_SCALED_BASELINES = ("overlap_transformer", "projection_fusion")
# Training recipe that belongs to a baseline's method: MinkLoc++ trains its late fusion
# with a loss on the fused descriptor plus one on each branch (weights 1 and this, each).
_BASELINE_TRAIN = {"late_fusion": dict(branch_loss_weight=0.5)}


def _model_config(size: str) -> ml_collections.ConfigDict:
    m = ml_collections.ConfigDict()
    m.name = "lcpr"
    m.branches = ("image", "points", "fusion")
    # Image branch: Conv-Patch Embedding.
    m.conv_channels = 16
    m.patch_size = 8
    # Standardise each image over its own pixels before the image branch (not in the paper,
    # off at `paper` and `tiny`): on the demo the image branch then generalises across towns
    # and lighting (its max F1 on towns 02/08/09: 0.15-0.26, was 0.10-0.17; README, Train).
    m.image_standardise = size == ""
    # Token width D shared by both modalities and the fusion branch.
    m.token_dim = 256
    m.num_heads = 4
    m.depth = 2
    m.mlp_ratio = 4
    m.dropout = 0.0
    # Point branch: shared MLPs, then two FPS + kNN sample-and-group stages.
    m.point_mlp_dims = (64, 64)
    m.num_centres = (512, 256)
    m.num_neighbours = 32
    m.stage_dims = ((128, 128), (256, 256))
    m.fps_start_index = 0
    # Describe the cloud also turned by 180 degrees (2) and average (models/turns.py; not in the
    # paper, 1 = off): a revisit driven the other way then matches (docs/cross_scene.md).
    m.point_turns = 1
    # How the branches weigh in the global descriptor (models/lcpr.py): "learned", the
    # paper's raw concatenation, or "equal", each branch L2-normalised first (not in the
    # paper; docs/cross_scene.md, "Equal branch weights").
    m.branch_weighting = "learned"
    # External Transformer.
    m.interaction = True
    m.fusion_stage = "irffn"  # or "concat"
    # NeXtVLAD aggregation.
    m.vlad_expansion = 2
    m.vlad_groups = 8
    m.vlad_clusters = 64
    m.vlad_output_dim = 256
    # Training details of the layers (lcpr_jax/models/init.py), for LCPR and the baselines.
    # BatchNorm running-statistics momentum in Flax's convention: 0.9 is PyTorch's default
    # 0.1, what the paper's authors (PyTorch) ran; Flax's own default is 0.99.
    m.bn_momentum = 0.9
    # Dense/Conv initialisers: "torch" (U(+-1/sqrt(fan_in)) weights and biases, PyTorch's
    # default, the paper's) or "flax" (lecun normal, zero bias).
    m.init = "torch" if size == "paper" else "flax"
    if size == "tiny":
        m.conv_channels = 8
        m.token_dim = 64
        m.depth = 1
        m.point_mlp_dims = (16, 16)
        m.num_centres = (64, 32)
        m.num_neighbours = 8
        m.stage_dims = ((32, 32), (64, 64))
        m.vlad_groups = 4
        m.vlad_clusters = 8
        m.vlad_output_dim = 32
    elif size == "":
        m.conv_channels = 16
        m.token_dim = 64
        m.depth = 1
        m.point_mlp_dims = (32, 32)
        m.num_centres = (256, 128)
        m.num_neighbours = 16
        m.stage_dims = ((64, 64), (64, 64))
        m.vlad_groups = 4
        m.vlad_clusters = 16
        m.vlad_output_dim = 64
    return m


def _data_config(size: str) -> ml_collections.ConfigDict:
    d = ml_collections.ConfigDict()
    # "synthetic" generates the embedded world into `root` on first use and then
    # reads it with the KITTI reader; "kitti", "nclt" and "generic" read a user's copy.
    d.format = "synthetic"
    d.root = "data/synthetic"
    # Sequences the synthetic world writes under `root` on first use:
    # (sequence id, preset, world seed, frames). Same seed = same town.
    # One training town of 400 frames taught the network that town: trained, the fused
    # descriptor scored 0.153 max F1 on town 02, below the untrained network's 0.321.
    # Six towns of several presets (1400 frames) give it 0.567 (README, Train).
    d.synthetic_sequences = (
        ("00", "urban-loop", 0, 400),  # training towns: 00, 03-07
        ("01", "urban-loop", 1, 300),  # validation town
        ("02", "urban-loop", 2, 400),  # evaluation town (reverse revisits: configs/cross_scene.py)
        ("03", "urban-loop", 3, 200),
        ("04", "urban-reverse", 4, 200),
        ("05", "urban-offset", 5, 200),
        ("06", "urban-loop", 6, 200),
        ("07", "urban-rain", 7, 200),
        # More evaluation towns, generated only when asked for:
        #   python evaluate.py --workdir runs/demo --sequences 02 08 09
        ("08", "urban-loop", 8, 300),
        ("09", "urban-loop", 9, 300),
    )
    d.cache_dir = ""  # empty: <root>/cache
    d.train_sequences = ("00", "03", "04", "05", "06", "07")
    d.val_sequences = ("01",)
    # Validation by the split protocol too: (database, queries) pairs of sequences; the
    # checkpoint score is the mean over val_sequences (loop) and these.
    d.val_splits = ()
    # Inputs of the network (docs/DESIGN.md section 1).
    d.image_size = (96, 320)  # (H, W)
    d.num_points = 8192
    d.point_scale = 50.0  # metres are divided by this before the network
    d.max_range = 0.0  # metres; 0 keeps every point
    d.ground_normalise = False
    # Range images of the full scans as an extra network input (data/range_cache.py);
    # height 0: off. The overlap_transformer recipe sets them to its projection.
    d.range_image = ml_collections.ConfigDict(
        dict(height=0, width=0, fov_up=3.0, fov_down=-25.0, max_range=50.0)
    )
    # Training tuples (docs/DESIGN.md section 2).
    d.d_pos = 5.0
    d.d_neg = 50.0
    d.time_exclusion_s = 10.0  # same-sequence positives closer in time are skipped
    # The paper trains on (query, positive, negative) triplets: one negative a tuple.
    d.num_negatives = 1 if size == "paper" else 2
    # No revisit positive for a query: use its neighbours within d_pos closer in time.
    d.neighbour_positives = True
    # Sequences share one world frame (NCLT sessions, seasons): mine tuples across them.
    d.shared_world_frame = False
    # ... or only some of them: tuples of sequence names that share one frame (consecutive
    # in train_sequences), e.g. (("03", "04"),) for two sessions of one town among others.
    d.frame_groups = ()
    # Negatives: "random" beyond d_neg, or "hard": every train.mining_every steps the
    # training frames are embedded with the current weights and each query's negatives come
    # from its hard_negative_pool nearest (by descriptor) frames beyond d_neg, each slot a
    # random negative instead with probability random_negative_fraction (lcpr_jax/data/mining.py).
    d.mining = "random"
    d.hard_negative_pool = 10
    d.random_negative_fraction = 0.25
    d.hard_positives = False  # hard mining: the positive farthest by descriptor, not a random one
    d.prefetch = 2
    # Reading and preparing (lcpr_jax.data.readers / prepare).
    d.seed = 0  # point resampling: frame i of a sequence uses the seed (seed, i)
    d.max_gap_factor = 5.0  # a time gap above this many median frame periods is an error (0: off)
    d.allow_time_gaps = False  # ... unless this is set
    # Read no images even where the sequences have them (KITTI / NCLT without their camera
    # folders): caches, batches and the network then hold points only. A generic sequence
    # without an `image` column is LiDAR-only either way. Needs a model that reads no
    # images: lidar_only, pointnetvlad or overlap_transformer.
    d.lidar_only = False
    # Augmentation (off for the paper, on for the demo).
    d.augment = False
    d.augment_yaw_deg = 10.0
    d.augment_translation_m = 0.5
    d.augment_color_jitter = 0.2
    # Further augmentation, each off at 0 (configs/cross_scene.py turns them on; see
    # lcpr_jax/data/augment.py): image crop-resize (fraction of the size), gamma (log range),
    # hue (turns), blur (max sigma, pixels), noise (max sigma, 0-255); point dropout (max
    # fraction, refilled by copies) and jitter (sigma, metres).
    d.augment_crop = 0.0
    d.augment_gamma = 0.0
    d.augment_hue = 0.0
    d.augment_blur = 0.0
    d.augment_noise = 0.0
    d.augment_point_dropout = 0.0
    d.augment_point_jitter = 0.0
    if size == "tiny":
        # Its own towns (120 frames) beside the demo's, which the demo's would otherwise be
        # asked to replace (data/pipeline.ensure_synthetic refuses).
        d.root = "data/synthetic-tiny"
        d.image_size = (48, 128)
        d.num_points = 1024
        d.synthetic_sequences = (("00", "urban-loop", 0, 120), ("01", "urban-loop", 1, 120))
        d.train_sequences = ("00",)
        d.val_sequences = ("01",)
    elif size == "":
        d.image_size = (64, 192)
        d.num_points = 2048
        d.augment = True
        # Hard negatives refreshed every 50 steps (train.mining_every): fused max F1 on towns
        # 02/08/09 0.721 mean over two seeds, against 0.672 with random ones (README, Train).
        d.mining = "hard"
        # Negatives from 7.5 m on, not 50: the places a few metres past the 5 m revisit
        # radius are the evaluation's false positives, and a recipe that never contrasts
        # them does not learn them apart. Fused max F1 on towns 02/08/09, mean of two seeds:
        # 0.805 against 0.697 at 50 m (10 m 0.779, 20 m 0.751 with one seed; README, Train).
        d.d_neg = 7.5
    return d


def _train_config(size: str) -> ml_collections.ConfigDict:
    t = ml_collections.ConfigDict()
    t.optimizer = "sgd"  # sgd | adam | adamw
    t.learning_rate = 1e-4
    t.schedule = "constant"  # constant | cosine | warmup_cosine
    t.warmup_steps = 0
    t.momentum = 0.5
    t.weight_decay = 5e-4
    t.batch_size = 16  # tuples per step, global over all devices
    t.num_epochs = 100
    t.max_steps = 0  # 0: num_epochs decides
    # The paper's loss is the plain triplet; the demo trains batch-hard (hardest negative
    # over the whole batch), which did best in 50- and 200-step CPU runs (README, Train).
    t.loss = {"paper": "triplet", "": "batch_hard"}.get(size, "lazy_triplet")
    t.margin = 0.5
    # batch_hard only: > 0 adds the quadruplet-style term of losses.batch_hard_loss (each
    # anchor's positives closer than the batch's closest pair of other places by this much).
    t.global_margin = 0.0
    # Weight of one extra loss per branch descriptor (models with `descriptor_and_branches`,
    # lcpr and late_fusion); 0 trains on the global descriptor alone.
    t.branch_loss_weight = 0.0
    t.mining_every = 0  # data.mining "hard": steps between refreshes; 0: once an epoch
    t.log_every = 10
    t.eval_every = 0  # steps between validations; 0: once per epoch
    t.checkpoint_every = 0  # steps between checkpoints; 0: once per epoch
    t.keep_checkpoints = 2
    # A run (workdir: its best checkpoint; or a step folder) whose modules of the same
    # shapes start this one's weights (lcpr_jax/train/warm_start.py); "" initialises all.
    t.init_from = ""
    # Learning-rate multipliers of top-level modules (lcpr_jax/train/module_lr.py), e.g.
    # "image_*:0.1" (a tenth), "image_*:0" (frozen weights); "" trains every module alike.
    t.lr_scales = ""
    # auto: jit on one device, shard_map over a 1-D mesh "data" on several; or single | pmap.
    t.driver = "auto"
    if size == "tiny":
        t.batch_size = 4
        t.num_epochs = 2
    elif size == "":
        t.optimizer = "adamw"
        t.learning_rate = 1e-3
        t.weight_decay = 1e-4
        t.batch_size = 8
        # 200 steps (about 1.1 epochs of the six towns), validated every 50: the fused
        # descriptor's validation max F1 peaked at step 100-200 in the runs of the README.
        t.max_steps = 200
        t.eval_every = 50
        t.checkpoint_every = 50
        t.mining_every = 50
    return t


def _eval_config() -> ml_collections.ConfigDict:
    e = ml_collections.ConfigDict()
    e.protocol = "loop"  # loop | split
    e.sequences = ("02",)  # loop protocol: each sequence on its own
    e.database_sequences = ()  # split protocol
    e.query_sequences = ()
    e.d_pos = 5.0
    e.min_gap = 50
    e.batch_size = 16
    e.scan_context = True  # add the training-free Scan Context row
    e.tiny_images = False  # add the training-free camera row (lcpr_jax/handcrafted/tiny_images.py)
    e.tsne = False
    # Loop closures for a pose graph (lcpr_jax/evaluation/verify.py, sequence.py): rows
    # "+ verification" register each query's top verify_top_k candidates (0: off) and accept
    # those whose ICP fitness (share of wall/pole points matched) is at least verify_fitness
    # (0.6 m voxel: true pairs under a metre apart 0.64-0.78 on KITTI 00, about 0.7 in the
    # synthetic town, 4-5 m apart down to 0.31; other places mostly 0.02-0.2); "+ sequence"
    # averages distances over sequence_length frames (0 or 1: off).
    e.verify_top_k = 3
    e.verify_fitness = 0.3
    e.verify_voxel = 0.6  # metres, the grid of the downsampled scans verification reads
    # Candidates are registered in the descriptor's order until one reaches
    # verify_stop_fitness (0: register all top k and keep the best; see verify.py for why
    # 0.5 and not lower). verify_max_sc_distance > 0
    # rejects a pair whose Scan Context distance is above it before any ICP (0: off).
    e.verify_stop_fitness = 0.5
    e.verify_max_sc_distance = 0.0
    # Accepted candidates rank by 1 - fitness + verify_translation_weight per metre of the
    # registered translation (verify.loop_distance; 0: by fitness alone): of two fitting
    # frames the nearer is the surer loop (the lane-offset town's false loops were frames
    # 5-6 m away, registered correctly).
    e.verify_translation_weight = 0.03
    # > 0 rejects a registration whose inliers barely pin the weakest horizontal direction
    # (verify.horizontal_constraint; 0.03 helped town 02's R@100%P but cut its Recall@1: off).
    e.verify_min_constraint = 0.0
    e.sequence_length = 0
    # A "+ whitening" row: the descriptor PCA-whitened on data.train_sequences' descriptors
    # (retrieval/whitening.py; eigenvalue ** whiten_power, -0.5 full whitening, 0: off),
    # keeping whiten_dims principal directions (0: all); saved as eval/whitening.npz, which
    # LoopDetector.from_checkpoint then uses. -0.25, chosen on the validation town 01 (0.853
    # max F1 against 0.823 with -0.5 and 0.812 without; the second seed 0.829 / 0.823 /
    # 0.792), gave the demo checkpoint 0.833 / 0.922 / 0.887 on towns 02 / 08 / 09 against
    # 0.768 / 0.864 / 0.875 (README "What make demo does"). The paper-size recipes inherit
    # it, not measured there (kitti_bev.py sets its own).
    e.whiten_power = -0.25
    # Further powers to try: each whitened row then keeps the one of best mean max F1 on
    # data.val_sequences and data.val_splits (whiten_power on a tie; evaluation/
    # whitening_choice.py), recorded in results.json ("whitening_powers"); (): whiten_power
    # for every row. The rows do not agree on one power (-0.5 won the cross-scene
    # benchmark's validation towns for most rows, -0.25 the demo's town 01 with one draw).
    e.whiten_power_choices = (-0.5,)
    e.whiten_dims = 0
    # The branch rows get "+ whitening" rows too, each branch whitened by its own fit on the
    # training sequences (one embedding for all), so that the whitened fused descriptor is
    # compared with whitened branches (README "4. Evaluate").
    e.whiten_branches = True
    # Each network row describes a frame by the mean descriptor of point_draws random draws
    # of its scan's points (evaluation/point_draws.py; draw k is the cache of data.seed + k,
    # prepared beside the first; 1: the cache's one draw, as training sees it). 8, chosen
    # on the validation town 01: whitened max F1 0.853 / 0.897 / 0.912 with 1 / 4 / 8 draws
    # (the second seed 0.829 / 0.870 / 0.892); town 02 0.833 -> 0.929 (0.833 -> 0.878).
    # The evaluation embeds every frame 8 times (README "What make demo does"); the
    # paper-size recipes inherit it, not measured there (kitti_bev.py measured its own).
    e.point_draws = 8
    # The branches whose descriptors make up the scored global descriptor of a network
    # trained with several (models/descriptor_branches.py), e.g. points,fusion: LCPR
    # without its image branch's third, from the same checkpoint; (): all of model.branches.
    # Set for training, it is the descriptor training's validation scores, so the best
    # checkpoint is the best for it (the loss and the hard negatives stay the network's own
    # descriptor's; val_max_f1_all logs that one).
    # Not a recipe: on the cross-scene benchmark the validation towns preferred points +
    # fusion to the three branches for two seeds of five, and on fifteen held-out towns its
    # lead was within the spread (0.806 against 0.799; docs/cross_scene.md, "Two turns").
    e.branches = ()
    return e


def paper_sized(variant: str) -> str:
    """`variant` on the paper size unless it names `tiny` (tests, CPU smoke runs): what the
    dataset recipes (kitti.py, nclt.py, usvinland.py, campus.py) build on."""
    parts = [p for p in (variant or "").split("+") if p]
    return "+".join(parts if "tiny" in parts else ["paper", *parts])


def get_config(variant: str = "") -> ml_collections.ConfigDict:
    """Returns the config for `variant`: a size ("", "paper", "tiny") plus ablations."""
    parts = [p for p in (variant or "").split("+") if p]
    sizes = [p for p in parts if p in SIZES]
    ablations = [p for p in parts if p in ABLATIONS]
    baselines = [p for p in parts if p in BASELINES]
    unknown = [p for p in parts if p not in SIZES and p not in ABLATIONS and p not in BASELINES]
    if unknown or len(sizes) > 1 or len(baselines) > 1:
        raise ValueError(
            f"config variant {variant!r}: expected at most one of {list(SIZES[1:])}, any of "
            f"{sorted(ABLATIONS)} and at most one of {sorted(BASELINES)} joined by '+'"
        )
    size = sizes[0] if sizes else ""

    config = ml_collections.ConfigDict()
    config.variant = variant or "default"
    config.seed = 0
    config.model = _model_config(size)
    config.data = _data_config(size)
    config.train = _train_config(size)
    config.eval = _eval_config()
    if size == "tiny":
        config.eval.sequences = ("01",)
        config.eval.verify_top_k = 0  # tests and smoke runs: registration costs seconds
        config.eval.whiten_power = 0.0  # and embedding the training sequences again too
        config.eval.whiten_power_choices = ()  # and the validation ones
        config.eval.point_draws = 1  # and every sequence 8 times
    for name in ablations:
        config.model.update(ABLATIONS[name])
    for name in baselines:
        config.model.name = name
        config.model.branches = _BASELINE_BRANCHES[name]
        config.model.baseline = ml_collections.ConfigDict(BASELINES[name][size])
        config.train.update(_BASELINE_TRAIN.get(name, {}))
        if name in _SCALED_BASELINES:
            # A reference, so --config.data.point_scale=... reaches the network too.
            config.model.baseline.point_scale = config.data.get_ref("point_scale")
        if name == "overlap_transformer":
            # OverlapTransformer reads the range image of the whole scan, not of the
            # resampled points: the cache stores them, with the network's projection.
            r, m = config.data.range_image, config.model.baseline
            for key in ("height", "width", "max_range"):
                r[key] = m[key]
                m[key] = r.get_ref(key)
            m.fov_up, m.fov_down = r.get_ref("fov_up"), r.get_ref("fov_down")
    return config
