"""Command line: python -m lcpr_jax.data.synthetic --preset urban-loop --out data/synthetic"""

from __future__ import annotations

import argparse
import sys

from lcpr_jax.data.synthetic.layout import LAYOUTS
from lcpr_jax.data.synthetic.presets import PRESET_GROUPS, PRESETS
from lcpr_jax.errors import LcprError


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m lcpr_jax.data.synthetic",
        description="Write a synthetic camera-LiDAR sequence in the KITTI odometry layout "
        "(sequences/XX/{velodyne,image_2,calib.txt,times.txt}, poses/XX.txt).",
    )
    names = sorted(PRESETS) + sorted(PRESET_GROUPS)
    parser.add_argument(
        "--preset",
        required=True,
        choices=names,
        help="world and passes; 'seasons' writes summer and winter sessions of "
        "the same town as two consecutive sequences",
    )
    parser.add_argument("--out", required=True, help="dataset root (gets sequences/ and poses/)")
    parser.add_argument("--frames", type=int, default=500, help="frames per sequence (500)")
    parser.add_argument("--seed", type=int, default=0, help="world seed: same seed, same town (0)")
    parser.add_argument("--sequence", default="00", help="sequence name, two digits (00)")
    parser.add_argument(
        "--route",
        default=None,
        metavar="POSES.txt",
        help="follow a KITTI pose file instead of the preset's loop",
    )
    parser.add_argument(
        "--beams", type=int, default=64, choices=(16, 32, 64), help="LiDAR rings (64)"
    )
    parser.add_argument(
        "--azimuth-steps",
        type=int,
        default=None,
        help="LiDAR columns over 360 degrees (2083 with --sensor real, 1024 with ideal)",
    )
    parser.add_argument(
        "--sensor",
        default="real",
        choices=("real", "ideal"),
        help="real: HDL-64E beams, noise, drop, intensity, sweep motion and a real camera's "
        "exposure, noise and blur (default); ideal: exact geometry, clean images",
    )
    parser.add_argument(
        "--image-size",
        default="188x620",
        metavar="HxW",
        help="camera image size, height x width (188x620: half KITTI's 375x1242)",
    )
    parser.add_argument(
        "--layout",
        default=None,
        choices=sorted(LAYOUTS),
        help="town layout: residential (two-lane streets, KITTI 00-like; the default of "
        "urban presets), arterial (four lanes), suburban (front gardens, open fields), "
        "organic (an old town: curved streets of varying width, junctions at any angle)",
    )
    parser.add_argument(
        "--facade-recesses",
        default=None,
        choices=("on", "off"),
        help="house fronts with depth: window walls behind piers, recessed doorways, "
        "balconies (default: the layout's, on in organic towns only)",
    )
    parser.add_argument(
        "--camber",
        type=float,
        default=None,
        metavar="FALL",
        help="the road's fall from its crown to the gutter, e.g. 0.03 for 3 %% (default: the "
        "layout's, 0.02; organic 0.03); the car rolls with it",
    )
    parser.add_argument(
        "--hills",
        type=float,
        default=None,
        metavar="METRES",
        help="amplitude of the town's hills (default: the layout's, 2.2)",
    )
    parser.add_argument(
        "--lens-distortion",
        default=None,
        metavar="K1,K2[,P1,P2,K3]",
        help="render through a distorting lens (OpenCV's coefficients, e.g. "
        "--lens-distortion=-0.3,0.1: with '=' for a negative first one) and "
        "write distortion.txt beside calib.txt; default: rectified images as KITTI's",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)

    try:
        image_size = tuple(int(v) for v in args.image_size.lower().split("x"))
        assert len(image_size) == 2 and min(image_size) > 0
    except (ValueError, AssertionError):
        parser.error(f"--image-size {args.image_size!r}: expected HxW such as 188x620")

    distortion = None
    if args.lens_distortion is not None:
        try:
            distortion = [float(v) for v in args.lens_distortion.split(",")]
        except ValueError:
            parser.error(f"--lens-distortion {args.lens_distortion!r}: expected numbers a,b")

    from lcpr_jax.data.synthetic.generator import generate

    presets = PRESET_GROUPS.get(args.preset, (args.preset,))
    try:
        first = int(args.sequence)
        width = len(args.sequence)
    except ValueError:
        if len(presets) > 1:
            parser.error(f"--sequence {args.sequence!r}: a group preset needs a number")
        first, width = None, 0
    for k, name in enumerate(presets):
        sequence = args.sequence if first is None else f"{first + k:0{width}d}"
        try:
            path = generate(
                args.out,
                sequence,
                name,
                args.seed,
                args.frames,
                args.route,
                beams=args.beams,
                azimuth_steps=args.azimuth_steps,
                sensor=args.sensor,
                layout=args.layout,
                facade_recesses=None
                if args.facade_recesses is None
                else args.facade_recesses == "on",
                camber=args.camber,
                hills=args.hills,
                distortion=distortion,
                image_size=image_size,
                progress=not args.no_progress,
            )
        except LcprError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        print(f"{name}: wrote {path} (contact sheet: {path / 'contact_sheet.png'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
