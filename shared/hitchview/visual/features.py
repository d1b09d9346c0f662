"""Feature detection and matching: ORB (default), SIFT or AKAZE; ratio test and cross-check."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from hitchview.errors import ConfigError

__all__ = [
    "FEATURE_KINDS",
    "FeatureKind",
    "Features",
    "descriptor_distances",
    "detect",
    "make_detector",
    "match",
    "norm_of",
]

FeatureKind = Literal["orb", "sift", "akaze"]
FEATURE_KINDS: tuple[FeatureKind, ...] = ("orb", "sift", "akaze")
# ORB's FAST threshold: lower than OpenCV's 20 so that the grey ground texture of a yard yields corners.
ORB_FAST_THRESHOLD = 10
ORB_SCALE_FACTOR = 1.2
ORB_LEVELS = 6
# AKAZE's detector response threshold (OpenCV's default 0.001 finds few points on asphalt).
AKAZE_THRESHOLD = 0.0005


@dataclass(frozen=True)
class Features:
    """Keypoints of one image: positions (N, 2) float64 pixels (u, v), descriptors (N, D)."""

    points_px: NDArray[np.float64]
    descriptors: NDArray[Any]  # uint8 rows (ORB, AKAZE) or float32 rows (SIFT)

    def __len__(self) -> int:
        return len(self.points_px)


def make_detector(kind: FeatureKind, max_features: int) -> cv2.Feature2D:
    if kind == "orb":
        return cv2.ORB.create(
            nfeatures=max_features,
            scaleFactor=ORB_SCALE_FACTOR,
            nlevels=ORB_LEVELS,
            fastThreshold=ORB_FAST_THRESHOLD,
        )
    if kind == "sift":
        return cv2.SIFT.create(nfeatures=max_features)
    if kind == "akaze":
        # OpenCV 4 has cv2.AKAZE_create; OpenCV 5 moved AKAZE to the contrib modules
        # (cv2.xfeatures2d.AKAZE_create, only in the opencv-contrib builds).
        contrib = getattr(cv2, "xfeatures2d", None)
        create = getattr(cv2, "AKAZE_create", None) or getattr(contrib, "AKAZE_create", None)
        if create is None:
            raise ConfigError(
                f"features 'akaze': this OpenCV ({cv2.__version__}) has no AKAZE (OpenCV 5 moved it to "
                "the contrib modules: install opencv-contrib-python-headless), or choose orb or sift"
            )
        detector: cv2.Feature2D = create(threshold=AKAZE_THRESHOLD)
        return detector
    raise ValueError(f"features: expected one of {', '.join(FEATURE_KINDS)}, got {kind!r}")


def norm_of(kind: FeatureKind) -> int:
    """The descriptor distance: Hamming for the binary ORB / AKAZE descriptors, L2 for SIFT."""
    return cv2.NORM_L2 if kind == "sift" else cv2.NORM_HAMMING


def detect(detector: cv2.Feature2D, gray: NDArray[np.uint8], mask: NDArray[np.uint8] | None) -> Features:
    """Keypoints and descriptors of a (H, W) uint8 image inside mask (non-zero = search)."""
    keypoints, descriptors = detector.detectAndCompute(gray, mask)
    if descriptors is None or len(keypoints) == 0:
        return Features(np.zeros((0, 2)), np.zeros((0, 32), np.uint8))
    points = np.array([kp.pt for kp in keypoints], dtype=np.float64)
    return Features(points, descriptors)


# Set bits of every byte value: Hamming distances of binary descriptors by table lookup.
_POPCOUNT = np.array([bin(value).count("1") for value in range(256)], dtype=np.uint8)


def descriptor_distances(rows_a: NDArray[Any], rows_b: NDArray[Any], norm: int) -> NDArray[np.float64]:
    """(N,) distances between row i of rows_a and row i of rows_b (both (N, D)), in `norm`."""
    if norm == cv2.NORM_HAMMING:
        xor = np.bitwise_xor(rows_a.astype(np.uint8), rows_b.astype(np.uint8))
        return _POPCOUNT[xor].sum(axis=1, dtype=np.float64)
    diff = rows_a.astype(np.float64) - rows_b.astype(np.float64)
    return np.asarray(np.sqrt(np.sum(diff * diff, axis=1)))


def match(a: Features, b: Features, norm: int, ratio: float, cross_check: bool) -> NDArray[np.int64]:
    """(M, 2) index pairs (i in a, j in b): Lowe's ratio test a -> b, and mutual best when cross_check."""
    if len(a) < 2 or len(b) < 2:
        return np.zeros((0, 2), np.int64)
    matcher = cv2.BFMatcher(norm)
    forward = matcher.knnMatch(a.descriptors, b.descriptors, k=2)
    pairs = [
        (m[0].queryIdx, m[0].trainIdx)
        for m in forward
        if len(m) == 2 and m[0].distance < ratio * m[1].distance
    ]
    if not pairs:
        return np.zeros((0, 2), np.int64)
    out = np.array(pairs, dtype=np.int64)
    if cross_check:
        backward = matcher.match(b.descriptors, a.descriptors)
        best_in_a = np.full(len(b), -1, np.int64)
        for m in backward:
            best_in_a[m.queryIdx] = m.trainIdx
        out = out[best_in_a[out[:, 1]] == out[:, 0]]
    return out
