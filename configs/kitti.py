"""KITTI odometry recipe (paper Tables I and IV): train on 03 04 07 09 10 (the paper adds the
loop-free 07 and 09 for more tuples), evaluate 00 02 05 06 08 with the `loop` protocol.

  KITTI=/data/kitti/dataset   # holds sequences/XX/{velodyne,image_2,calib.txt,times.txt}, poses/
  python -m lcpr_jax.data.prepare --format kitti --root $KITTI \
      --sequences 00 02 03 04 05 06 07 08 09 10 --out $KITTI/cache
  python train.py --config configs/kitti.py --workdir runs/kitti --config.data.root=$KITTI
  python evaluate.py --workdir runs/kitti --checkpoint best

Expect (estimated from XLA FLOP counts, not measured on a GPU: none was available): a
training step of 16 tuples (64 frames) is ~0.9 TFLOP, so 100 epochs over the ~4,970 frames
of 03 04 07 09 10 (~310 steps an epoch) are ~28 PFLOP: about 1-2 h on one recent GPU, days
on a CPU (~55 GFLOP/s here). Activations for batch 16 are ~8-12 GB (the point stem's
[B, 512, 32, 67] and [B, 256, 32, 131] groups dominate); lower train.batch_size on a
smaller card. Evaluating the five sequences (~17,100 frames, trained + untrained) is ~160
TFLOP: minutes on a GPU, about an hour on a 2-core CPU.

Variants as in configs/default.py, e.g. configs/kitti.py:lidar_only for an ablation row;
configs/kitti.py:tiny swaps the paper size for the tiny one (smoke runs on a CPU).
"""

from configs import default


def get_config(variant: str = ""):
    config = default.get_config(default.paper_sized(variant))
    config.data.format = "kitti"
    config.data.root = "data/kitti/dataset"
    config.data.train_sequences = ("03", "04", "07", "09", "10")
    # The paper keeps the checkpoint with the best validation max F1 on its evaluation
    # sequences; hold one out instead (e.g. --config.data.val_sequences=09) for a clean split.
    config.data.val_sequences = ("00",)
    config.eval.protocol = "loop"
    config.eval.sequences = ("00", "02", "05", "06", "08")
    return config
