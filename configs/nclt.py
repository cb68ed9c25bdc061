"""NCLT recipe (paper Table II, seasonal change): train on 2012-01-08 and 2012-01-15, which
are also the database; queries 2012-02-05, 2012-06-15, 2012-12-01 and 2013-02-23 (`split`).

  NCLT=/data/nclt   # <date>/velodyne_sync/*.bin, <date>/lb3/Cam5/*.tiff, groundtruth_<date>.csv
  python -m lcpr_jax.data.prepare --format nclt --root $NCLT --sequences 2012-01-08 \
      2012-01-15 2012-02-05 2012-06-15 2012-12-01 2013-02-23 --out $NCLT/cache
  python train.py --config configs/nclt.py --workdir runs/nclt --config.data.root=$NCLT
  python evaluate.py --workdir runs/nclt --checkpoint best

Expect (estimated from FLOPs, not measured): ~57 TFLOP an epoch per 1,000 training frames
(~10 s on a recent GPU, ~20 min on a 2-core CPU), ~8-12 GB of GPU memory at batch 16;
evaluation ~9 GFLOP a frame (trained + untrained network).
"""

from configs import default

DATABASE = ("2012-01-08", "2012-01-15")
QUERIES = ("2012-02-05", "2012-06-15", "2012-12-01", "2013-02-23")


def get_config(variant: str = ""):
    config = default.get_config(default.paper_sized(variant))
    config.data.format = "nclt"
    config.data.root = "data/nclt"
    config.data.train_sequences = DATABASE
    config.data.val_sequences = ("2012-02-05",)
    # All sessions share NCLT's ground-truth frame, so tuples pair frames across sessions.
    config.data.shared_world_frame = True
    config.eval.protocol = "split"
    config.eval.database_sequences = DATABASE
    config.eval.query_sequences = QUERIES
    return config
