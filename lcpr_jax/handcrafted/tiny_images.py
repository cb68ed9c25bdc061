"""Tiny images (Torralba, Fergus and Freeman, PAMI 2008; patch-normalised as in SeqSLAM,
Milford and Wyeth, ICRA 2012): a training-free camera place descriptor.

An image becomes its grey levels shrunk to 12 x 40 pixels by area averaging, standardised
(zero mean, unit variance: a brighter or darker day changes nothing) and L2-normalised, so
the Euclidean search of every learned row ranks by cosine similarity. It is the camera's
counterpart of Scan Context in the tables: how much of a place a camera image carries
before any network learns it.
"""

from __future__ import annotations

import cv2
import numpy as np

SIZE = (12, 40)  # height, width: the aspect of the 96 x 320 camera images
UNIFORM_STD = 0.5  # grey levels


def describe_many(images: np.ndarray, size: tuple[int, int] = SIZE) -> np.ndarray:
    """uint8 `[N, H, W, 3]` RGB images -> float32 `[N, h * w]` unit descriptors."""
    height, width = size
    out = np.empty((len(images), height * width), np.float32)
    for i, image in enumerate(images):
        grey = cv2.cvtColor(np.asarray(image), cv2.COLOR_RGB2GRAY).astype(np.float32)
        small = cv2.resize(grey, (width, height), interpolation=cv2.INTER_AREA).ravel()
        small -= small.mean()
        # A uniform image (a lens cap, a black frame) becomes the zero vector, matching
        # nothing better than anything else, not its resampling's rounding blown up to a
        # unit vector: below half a grey level of spread it counts as uniform.
        norm = np.linalg.norm(small)
        out[i] = small / norm if norm > UNIFORM_STD * np.sqrt(small.size) else 0.0
    return out
