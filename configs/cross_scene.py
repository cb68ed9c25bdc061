"""Synthetic cross-scene benchmark (paper Tables I-III on the synthetic world): viewpoint,
seasonal and cross-scene change, one Markdown table with mean and spread over several
evaluation towns per column. Demo size by default (runs on a CPU).

  python -m lcpr_jax.experiments.cross_scene --workdir runs/cross_scene
  python -m lcpr_jax.experiments.cross_scene --workdir runs/cross_scene \
      --config configs/cross_scene.py:tiny --runs-variants pointnetvlad,projection_fusion

Variants as in configs/default.py (size "", "paper" or "tiny", plus ablations/baselines).

Towns (world seeds; a seed is a town, the same seed is the same town):
- training, seeds 10-15: one town of each preset (same direction, reverse, lane offset, rain,
  summer and winter sessions of one town sharing its world frame, waterway);
- validation, seeds 16-19: one town per column (what picks the best checkpoint);
- evaluation, seeds 30-44: `towns` towns per column, never seen in training or validation;
- held-out evaluation (`:holdout`, e.g. `configs/cross_scene.py:holdout` or
  `:late_fusion+holdout`), seeds 50-64 as sequences 50-67 beside the others: the same
  columns on towns that no choice was made on, to test a finding made on seeds 30-44 (train
  as usual, then score with `--skip-train` and this variant).
"""

import ml_collections

from configs import default

# Frames per sequence: (training, validation, evaluation, validation/evaluation waterway).
# A town loop is 1.5 m a frame long, so fewer frames give a smaller town (100 frames: ~50
# revisits, 22 on the reverse preset); the canal loop is at least 400 m, so 120 frames are
# ~7 m apart and still ~50 of them lie within d_pos of the other pass. Fewer frames than the
# earlier benchmark (400 a town): the 2-core CPU generates ~2 frames a second.
_FRAMES = {"": (300, 100, 100, 120), "paper": (300, 100, 100, 120), "tiny": (60, 40, 40, 160)}
# Evaluation towns per column (at least 3 give a spread); tiny: a smoke run.
_TOWNS = {"": 3, "paper": 3, "tiny": 2}

TRAIN_TOWNS = (
    # (name, preset, seed); summer and winter of seed 13 are one town, two sessions.
    ("00", "urban-loop", 10),
    ("01", "urban-reverse", 11),
    ("02", "urban-offset", 12),
    ("03", "seasons-summer", 13),
    ("04", "seasons-winter", 13),
    ("05", "waterway", 14),
    ("06", "urban-rain", 15),
)
VAL_TOWNS = (
    ("07", "urban-loop", 16),
    ("08", "urban-reverse", 17),
    ("09", "urban-offset", 18),
    ("10", "seasons-summer", 19),
    ("11", "seasons-winter", 19),
    ("12", "waterway", 16),  # a canal world: seed 16 is not the town of sequence 07
)
# Columns: (name, protocol, preset(s), first world seed of its evaluation towns).
COLUMNS = (
    ("same direction", "loop", ("urban-loop",), 30),
    ("reverse", "loop", ("urban-reverse",), 33),
    ("lane offset", "loop", ("urban-offset",), 36),
    ("summer -> winter", "split", ("seasons-summer", "seasons-winter"), 39),
    ("waterway", "loop", ("waterway",), 42),
)
# `:holdout`: every column's evaluation seeds moved by this much, its sequences numbered
# from HOLDOUT_FIRST_SEQUENCE (the usual ones are 20-37), so both sets live in one data root.
HOLDOUT_SEED_SHIFT = 20
HOLDOUT_FIRST_SEQUENCE = 50


def _frames(preset: str, n: int, water_n: int) -> int:
    return water_n if preset == "waterway" else n


def get_config(variant: str = ""):
    parts = [p for p in (variant or "").split("+") if p]
    holdout = "holdout" in parts
    config = default.get_config("+".join(p for p in parts if p != "holdout"))
    size = next((p for p in parts if p in ("paper", "tiny")), "")
    train_n, val_n, eval_n, water_n = _FRAMES[size]
    num_towns = _TOWNS[size]
    d = config.data
    d.format = "synthetic"
    d.root = "data/cross_scene" if size != "tiny" else "data/cross_scene_tiny"
    specs = [(n, p, s, _frames(p, train_n, max(train_n, water_n))) for n, p, s in TRAIN_TOWNS]
    specs += [(n, p, s, _frames(p, val_n, water_n)) for n, p, s in VAL_TOWNS]
    columns = []
    number = HOLDOUT_FIRST_SEQUENCE if holdout else 20
    for name, protocol, presets, first_seed in COLUMNS:
        first_seed += HOLDOUT_SEED_SHIFT if holdout else 0
        towns = []
        for t in range(num_towns):
            town = []
            for preset in presets:  # split: the database session, then the queries
                seq = f"{number:02d}"
                number += 1
                specs.append((seq, preset, first_seed + t, _frames(preset, eval_n, water_n)))
                town.append(seq)
            towns.append(tuple(town))
        columns.append((name, protocol, tuple(towns)))
    d.synthetic_sequences = tuple(specs)
    d.train_sequences = tuple(n for n, _, _ in TRAIN_TOWNS)
    d.val_sequences = ("07", "08", "09", "12")  # loop protocol
    d.val_splits = (("10", "11"),)  # split protocol: (database, queries)
    # The two seasons of training town 13 share one world frame: mined across them.
    d.frame_groups = (("03", "04"),)
    # Training: hard negatives and every augmentation (lcpr_jax/data/augment.py).
    d.mining = "hard"
    # Negatives beyond 50 m, not the demo's 7.5 m: with 7.5 m LCPR gained 0.02-0.12 on
    # same direction, lane offset and summer -> winter and lost 0.03-0.09 on reverse and
    # the canal (two seeds each; mean of the columns 0.642 / 0.643 against 0.633 / 0.621;
    # 10 m alike), and reverse is where LCPR is furthest behind already
    # (docs/cross_scene.md, the ablations); the table's rows are trained so.
    d.d_neg = 50.0
    d.augment = True
    d.augment_gamma = 0.2
    d.augment_hue = 0.03
    d.augment_blur = 1.0
    d.augment_noise = 4.0
    d.augment_crop = 0.1
    d.augment_point_dropout = 0.1
    d.augment_point_jitter = 0.02
    config.eval.scan_context = True
    config.eval.tiny_images = True  # the camera's training-free row, beside Scan Context
    # "+ verification" rows for LCPR and Scan Context (issue 16's targets are on this table);
    # registering the top 3 of the ~960 evaluation queries costs a few minutes.
    config.eval.verify_top_k = 3 if size != "tiny" else 0
    config.eval.min_gap = 50 if size != "tiny" else 10
    # Each network row averages 8 draws of each frame's points (configs/default.py), chosen
    # on the validation towns: LCPR's mean max F1 over the loop towns 07/08/09/12 0.598 ->
    # 0.653 (whitened 0.597 -> 0.673) with 1 -> 8 draws, the second training seed 0.599 ->
    # 0.682 (0.605 -> 0.686); summer -> winter 10 -> 11 0.907 -> 0.936 (0.942 -> 0.990),
    # the second seed 0.969 -> 0.990 (0.985 -> 0.995).
    # The tiny smoke run keeps one (configs/default.py).
    if size != "tiny":
        config.eval.point_draws = 8

    b = ml_collections.ConfigDict()
    # Table columns: (name, protocol, towns); a town is (sequence,) for loop, and
    # (database, queries) for split.
    b.columns = tuple(columns)
    # Columns that also report recall at 100 % precision (paper Table III).
    b.recall_columns = tuple(name for name, *_ in COLUMNS)
    # Extra trained rows (ablations, baselines of configs/default.py), e.g. ("pointnetvlad",).
    b.runs_variants = ()
    config.benchmark = b
    if size == "":
        # The training budget of every trained row (stated under the table), the demo's:
        # 200 steps, hard negatives refreshed every 50 (each refresh embeds the 2100
        # training frames); LCPR's ~10 minutes on the 2-core CPU.
        config.train.max_steps = 200
        config.train.eval_every = 50
        config.train.checkpoint_every = 50
        config.train.mining_every = 50
    if size == "tiny":
        config.data.d_neg = 25.0  # tiny towns are ~50 m across
        config.eval.batch_size = 8
        config.data.prefetch = 1
    return config
