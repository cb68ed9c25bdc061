"""Campus recipe (the paper's SEU-s, Table I): a campus route driven three times, sequence 00
as the database, 01 (same direction) and 02 (reverse) as queries, `split` protocol, with the
KITTI-trained network. Any rig works through the generic folder format (README).

  CAMPUS=/data/campus_generic   # <root>/00/poses.csv, scans/, images/; likewise 01, 02
  python -m lcpr_jax.data.prepare --format generic --root $CAMPUS --sequences 00 01 02 \
      --out $CAMPUS/cache
  python evaluate.py --workdir runs/kitti --checkpoint best \
      --config configs/campus.py --config.data.root=$CAMPUS --out runs/kitti/eval_campus

Expect (estimated from FLOPs): ~9 GFLOP a frame (trained + untrained network), ~2 GB of
GPU memory at eval batch 16; no training.
"""

from configs import default


def get_config(variant: str = ""):
    config = default.get_config(default.paper_sized(variant))
    config.data.format = "generic"
    config.data.root = "data/campus"
    config.data.train_sequences = ("00",)
    config.data.val_sequences = ("01",)
    # The sessions are georeferenced (RTK) in one frame.
    config.data.shared_world_frame = True
    config.eval.protocol = "split"
    config.eval.database_sequences = ("00",)
    config.eval.query_sequences = ("01", "02")
    return config
