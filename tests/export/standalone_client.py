"""Runs descriptor.onnx on raw frames with numpy, OpenCV and onnxruntime only.

Usage: python standalone_client.py EXPORT_DIR FRAMES.npz OUT.npy
FRAMES.npz holds image_<i> (uint8 [h, w, 3] RGB) and scan_<i> (float [n, >=3] metres).
Everything it does to a frame is read from EXPORT_DIR/model.json: this file is what a
deployment outside this repository would write, and it imports nothing from it.
"""

import json
import sys
from pathlib import Path

import cv2
import numpy as np
import onnxruntime as ort


def preprocess_image(image, spec):
    height, width = spec["resize"]
    if image.shape[:2] != (height, width):
        interp = cv2.INTER_AREA if image.shape[0] > height else cv2.INTER_LINEAR
        image = cv2.resize(image, (width, height), interpolation=interp)
    mean, std = np.float32(spec["mean"]), np.float32(spec["std"])
    return ((image.astype(np.float32) / 255.0 - mean) / std).astype(np.float32)


def preprocess_scan(scan, spec):
    xyz = np.asarray(scan, np.float32)[:, :3]
    keep = np.isfinite(xyz).all(axis=1)
    if spec["max_range"] > 0:
        keep &= np.einsum("ij,ij->i", xyz, xyz) <= spec["max_range"] ** 2
    xyz = xyz[keep]
    replace = len(xyz) < spec["num_points"]
    idx = np.random.default_rng(spec["seed"]).choice(len(xyz), spec["num_points"], replace=replace)
    if not replace:
        idx.sort()
    out = xyz[idx]
    if spec["ground_normalise"]:
        out = out.copy()
        out[:, 2] -= np.percentile(out[:, 2], 5)
    return (out / np.float32(spec["point_scale"])).astype(np.float32)


def main(export_dir, frames_file, out_file):
    card = json.loads((Path(export_dir) / "model.json").read_text())
    prep = card["preprocessing"]
    frames = np.load(frames_file)
    count = len([k for k in frames.files if k.startswith("image_")])
    images = np.stack([preprocess_image(frames[f"image_{i}"], prep["image"]) for i in range(count)])
    points = np.stack([preprocess_scan(frames[f"scan_{i}"], prep["points"]) for i in range(count)])
    session = ort.InferenceSession(
        str(Path(export_dir) / card["files"]["onnx"]["file"]), providers=["CPUExecutionProvider"]
    )
    feeds = {"images": images, "points": points}
    names = [i.name for i in session.get_inputs()]
    out = session.run([card["output"]["name"]], {n: feeds[n] for n in names})[0]
    np.save(out_file, out)


if __name__ == "__main__":
    main(*sys.argv[1:4])
