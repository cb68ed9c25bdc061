"""Imported under no_open3d.py by the test: the package's main parts import without Open3D,
and the two places that need it say so in one sentence naming the extra."""

import sys
import tempfile
from pathlib import Path

import lcpr_jax.evaluation.loop_detector  # noqa: F401
import lcpr_jax.evaluation.run  # noqa: F401
import lcpr_jax.experiments.cross_scene  # noqa: F401
import lcpr_jax.models  # noqa: F401
import lcpr_jax.train.loop  # noqa: F401
import train  # noqa: F401 - the entry point, as a user runs it (defines its flags)
from lcpr_jax.data.scans import read_scan
from lcpr_jax.data.synthetic.sensors import RayScene
from lcpr_jax.errors import MissingPackageError

assert not [m for m in sys.modules if m.split(".")[0] == "open3d"], "open3d was imported"
messages = []
with tempfile.TemporaryDirectory() as tmp:
    pcd = Path(tmp) / "scan.pcd"
    pcd.write_text("not read\n")
    for call in (lambda: read_scan(pcd), lambda: RayScene([])):
        try:
            call()
        except MissingPackageError as err:
            messages.append(str(err))
print("\n".join(messages))
