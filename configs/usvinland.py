"""USVInland recipe (paper Table III, cross-scene): the KITTI-trained network evaluated on the
inland waterway sequences H05_9_115_700 (mist) and N03_2_80_536 (overcast), `loop` protocol,
with recall at 100 % precision reported beside max F1. USVInland is read through the generic
folder format (README, "Your own data"): convert each sequence to <root>/<seq>/poses.csv,
scans/ and images/ first.

  USV=/data/usvinland_generic
  python -m lcpr_jax.data.prepare --format generic --root $USV \
      --sequences H05_9_115_700 N03_2_80_536 --out $USV/cache
  python evaluate.py --workdir runs/kitti --checkpoint best \
      --config configs/usvinland.py --config.data.root=$USV --out runs/kitti/eval_usvinland

Expect (estimated from FLOPs): ~9 GFLOP a frame (trained + untrained network), ~2 GB of
GPU memory at eval batch 16; no training.

With --config, evaluate.py takes the data section from this file (the run keeps its model,
checkpoint and input sizes).
"""

from configs import default


def get_config(variant: str = ""):
    config = default.get_config(default.paper_sized(variant))
    config.data.format = "generic"
    config.data.root = "data/usvinland"
    # Training happens on KITTI (configs/kitti.py); these only matter if you fine-tune here.
    config.data.train_sequences = ("N03_2_80_536",)
    config.data.val_sequences = ("H05_9_115_700",)
    config.eval.protocol = "loop"
    config.eval.sequences = ("H05_9_115_700", "N03_2_80_536")
    return config
