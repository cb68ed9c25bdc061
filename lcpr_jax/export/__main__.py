"""python -m lcpr_jax.export --workdir DIR [--checkpoint best] [--out DIR/export]."""

import argparse
import json
import sys
from pathlib import Path

from lcpr_jax.errors import LcprError, writable_dir
from lcpr_jax.export.run import FORMATS, export_checkpoint


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lcpr_jax.export", description=__doc__)
    parser.add_argument("--workdir", required=True, help="training workdir (holds config.json)")
    parser.add_argument(
        "--checkpoint", default="best", help="best | latest | PATH of a step folder"
    )
    parser.add_argument("--out", default=None, help="output folder (default WORKDIR/export)")
    parser.add_argument("--formats", default=",".join(FORMATS), help="comma-separated: jax,onnx")
    args = parser.parse_args(argv)
    formats = tuple(f for f in args.formats.split(",") if f)
    from absl import logging

    logging.set_verbosity(logging.ERROR)  # Orbax notes on every restore
    try:
        # Before the checkpoint is restored and traced; made later (it may still be missing).
        out = Path(args.out) if args.out else Path(args.workdir) / "export"
        writable_dir(out, "--out" if args.out else "export folder", create=False)
        card = export_checkpoint(args.workdir, args.checkpoint, args.out, formats)
    except (LcprError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(json.dumps({"files": sorted(card["files"]), "seconds": card["seconds"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
