"""Camera models: OpenCV's radial-tangential pinhole and equidistant fisheye, vectorised.

Frames and units (../shared/conventions.md):
- points and rays are in the camera optical frame, x right, y down, z forward (as OpenCV), metres
  for points (any unit works: projection only uses directions);
- pixels are (u, v) = (column, row) with pixel centres at integer coordinates, as OpenCV;
- "normalized" coordinates are K^-1 applied to pixels, before (distorted) or after (undistorted)
  the lens distortion, as OpenCV's `undistortPoints` returns them.

K is applied as a full upper-triangular matrix, u = fx x + skew y + cx, v = fy y + cy. OpenCV's
`projectPoints` ignores K[0, 1]; `fisheye.projectPoints` applies it as alpha = skew / fx. With the
usual skew = 0 both agree with this module exactly.

Validity (`valid`) is about geometry only: in front of the lens within `max_angle_rad` of the
optical axis, finite, and inside the monotonic part of the distortion curve. Whether a pixel falls
on the sensor is a separate question: `inside_image`, or `project(..., inside_image_only=True)`.
Invalid entries get NaN pixels or rays.

All methods accept any leading shape, (..., 3) points or (..., 2) pixels, and return float64.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Callable
from typing import Literal, Self, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

# Points per block in project / unproject: 256 KiB temporaries stay in cache (2x faster at 1 M).
CHUNK_POINTS = 1 << 15
# Pinhole: a ray at 90 degrees never meets the image plane; the default field of view stops here.
PINHOLE_MAX_ANGLE_CAP_DEG = 89.0
# Pinhole: the fold search (where the distorted radius stops growing) goes this close to 90 deg.
PINHOLE_SEARCH_LIMIT_DEG = 89.9
# Fisheye: the default field of view never exceeds this half angle, whatever the image corners say
# (a calibration is unconstrained far beyond the angles its target covered).
FISHEYE_MAX_ANGLE_CAP_DEG = 110.0
# Fisheye: the fold search covers the whole sphere of directions.
FISHEYE_SEARCH_LIMIT_DEG = 180.0
# Default field of view: this much beyond the farthest image border pixel, so that every pixel of
# the image unprojects as valid despite rounding (bounded by the fold and the cap).
DEFAULT_FOV_MARGIN_DEG = 0.5
# Image border samples per edge used to find the largest angle the image sees.
BORDER_SAMPLES_PER_EDGE = 64
# Samples of the distortion curve: fold search and the look-up table that seeds Newton.
CURVE_SAMPLES = 4096
# Directions sampled around the optical axis when tangential terms make the fold direction-dependent.
FOLD_DIRECTION_SAMPLES = 90
# Bisection steps that refine the fold between two curve samples (2^-60 of a sample step).
FOLD_BISECTION_STEPS = 60
# Entries of the uniform-in-y table that seeds the inverse of a distortion curve.
SEED_TABLE_SIZE = 16384
# unproject: residual |distort(solution) - measured| in pixels below which Newton has converged.
UNPROJECT_TOLERANCE_PX = 1e-7
# Newton iterations (bounds; typically 1-2 from the table seeds): 1-D radial, 2-D tangential.
NEWTON_MAX_ITERATIONS_1D = 8
NEWTON_MAX_ITERATIONS_2D = 20
# Fixed-point corrections of the tangential shift that refine the 2-D Newton seed.
TANGENTIAL_SEED_STEPS = 2
# Distortion coefficient counts OpenCV accepts for the radial-tangential model.
PINHOLE_D_LENGTHS = (0, 4, 5, 8)
FISHEYE_D_LENGTH = 4


def _as_array(values: ArrayLike, last: int, name: str) -> FloatArray:
    array = np.asarray(values, dtype=np.float64)
    if array.ndim == 0 or array.shape[-1] != last:
        raise ValueError(f"{name}: expected shape (..., {last}), got {array.shape}")
    return array


def _validate_intrinsics(K: ArrayLike, width: int, height: int) -> FloatArray:
    K_array = np.array(K, dtype=np.float64)  # a copy: the camera freezes it
    if K_array.shape != (3, 3):
        raise ValueError(f"K: expected a 3x3 matrix, got shape {K_array.shape}")
    if not np.all(np.isfinite(K_array)):
        raise ValueError("K: non-finite entries")
    if K_array[0, 0] <= 0.0 or K_array[1, 1] <= 0.0:
        raise ValueError(f"K: focal lengths must be positive, got fx={K_array[0, 0]}, fy={K_array[1, 1]}")
    if K_array[1, 0] != 0.0 or np.any(K_array[2] != (0.0, 0.0, 1.0)):
        raise ValueError("K: expected [[fx, skew, cx], [0, fy, cy], [0, 0, 1]]")
    for name, value in (("width", width), ("height", height)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value <= 0:
            raise ValueError(f"{name}: expected a positive integer, got {value!r}")
    return K_array


def _validate_distortion(D: ArrayLike | None, lengths: tuple[int, ...]) -> FloatArray:
    D_array = np.array(D if D is not None else [], dtype=np.float64).ravel()
    if D_array.size not in lengths:
        raise ValueError(f"D: expected {' or '.join(map(str, lengths))} coefficients, got {D_array.size}")
    if not np.all(np.isfinite(D_array)):
        raise ValueError("D: non-finite coefficients")
    return D_array


def _first_fold(is_increasing: Callable[[FloatArray], BoolArray], samples: FloatArray) -> float:
    """The first sample parameter where the curve stops increasing, refined by bisection.

    `samples` increase from 0; returns samples[-1] when the curve increases over all of them.
    """
    ok = is_increasing(samples)
    bad = np.flatnonzero(~ok)
    if bad.size == 0:
        return float(samples[-1])
    if bad[0] == 0:
        return 0.0
    lo, hi = float(samples[bad[0] - 1]), float(samples[bad[0]])
    for _ in range(FOLD_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        if is_increasing(np.array([mid]))[0]:
            lo = mid
        else:
            hi = mid
    return lo


class _MonotonicInverse:
    """Inverse of an increasing curve y = g(x) on [0, x_max]: table look-up, then Newton.

    The seed table is uniform in warp(y) (identity, or arctan for curves reaching far out), so a
    look-up is an index computation rather than a search. Vectorised with a bounded number of
    iterations; stops early once every query converged.
    """

    def __init__(
        self,
        g_and_slope: Callable[[FloatArray], tuple[FloatArray, FloatArray]],
        x_samples: FloatArray,
        tolerance: float,
        warp: Callable[[FloatArray], FloatArray] | None = None,
    ) -> None:
        self._g_and_slope = g_and_slope
        self._warp = warp
        self.x_max = float(x_samples[-1])
        y_samples, _ = g_and_slope(x_samples)
        self.y_max = float(y_samples[-1])
        w_samples = y_samples if warp is None else warp(y_samples)
        w_uniform = np.linspace(0.0, w_samples[-1], SEED_TABLE_SIZE)
        self._x_seed = np.interp(w_uniform, w_samples, x_samples)
        self._x_seed_step = np.diff(self._x_seed, append=self._x_seed[-1])
        self._index_per_w: float = (SEED_TABLE_SIZE - 1) / w_samples[-1] if w_samples[-1] > 0.0 else 0.0
        self._tolerance = tolerance

    def seed(self, y: FloatArray) -> FloatArray:
        """Linear interpolation in the uniform table; y is expected in [0, y_max]."""
        position = (y if self._warp is None else self._warp(y)) * self._index_per_w
        index = np.minimum(position.astype(np.intp), SEED_TABLE_SIZE - 1)
        return self._x_seed[index] + (position - index) * self._x_seed_step[index]

    def __call__(self, y: FloatArray) -> tuple[FloatArray, BoolArray]:
        """x with g(x) = y, and whether it converged. Queries outside [0, y_max] do not converge."""
        inside = (y >= 0.0) & (y <= self.y_max)
        target = np.where(inside, y, 0.0)
        x = self.seed(target)
        for _ in range(NEWTON_MAX_ITERATIONS_1D):
            g, slope = self._g_and_slope(x)
            residual = g - target
            converged = np.abs(residual) <= self._tolerance
            if converged.all():
                break
            step = np.divide(residual, slope, out=np.zeros_like(residual), where=slope > 0.0)
            np.clip(x - step, 0.0, self.x_max, out=x)
        else:
            g, _ = self._g_and_slope(x)
            converged = np.abs(g - target) <= self._tolerance
        return x, converged & inside


def _in_chunks(
    flat: FloatArray, out_width: int, fn: Callable[[FloatArray], tuple[FloatArray, BoolArray]]
) -> tuple[FloatArray, BoolArray]:
    """Apply fn to blocks of CHUNK_POINTS rows of flat (N, k): (N, out_width) values and (N,) validity.

    Blocks keep the temporaries in cache (about twice as fast at a million points).
    """
    out = np.empty((flat.shape[0], out_width))
    valid = np.empty(flat.shape[0], dtype=bool)
    with np.errstate(all="ignore"):
        for start in range(0, flat.shape[0], CHUNK_POINTS):
            chunk = slice(start, start + CHUNK_POINTS)
            out[chunk], valid[chunk] = fn(flat[chunk])
    return out, valid


class CameraModel(abc.ABC):
    """A calibrated camera: intrinsics K, distortion D, image size and the angle the lens sees.

    Attributes:
        width, height: image size in pixels.
        K: (3, 3) float64 intrinsic matrix [[fx, skew, cx], [0, fy, cy], [0, 0, 1]], pixels.
        D: (n,) float64 distortion coefficients, as OpenCV orders them for the model.
        max_angle_rad: half field of view: the largest angle between a ray and +z that is valid.
        fold_angle_rad: the angle where the distortion curve stops increasing (or the search
            limit); max_angle_rad never exceeds it.
    """

    width: int
    height: int
    K: FloatArray
    D: FloatArray
    max_angle_rad: float
    fold_angle_rad: float

    def __init__(self, K: ArrayLike, D: FloatArray, width: int, height: int) -> None:
        self.K = _validate_intrinsics(K, width, height)
        self.K.setflags(write=False)
        self.D = D
        self.D.setflags(write=False)
        self.width = int(width)
        self.height = int(height)
        self._fx, self._skew, self._cx = (float(v) for v in self.K[0])
        self._fy, self._cy = float(self.K[1, 1]), float(self.K[1, 2])
        # Newton works in normalized units: one pixel there is 1 / focal length.
        self._tolerance_normalized = UNPROJECT_TOLERANCE_PX / max(self._fx, self._fy)

    # -- model-specific parts, in normalized coordinates -------------------------------------------

    @abc.abstractmethod
    def _project_normalized(
        self, X: FloatArray, Y: FloatArray, Z: FloatArray
    ) -> tuple[FloatArray, FloatArray, BoolArray]:
        """Distorted normalized (x, y) of points (X, Y, Z), and validity."""

    @abc.abstractmethod
    def _unproject_normalized(self, x: FloatArray, y: FloatArray) -> tuple[FloatArray, BoolArray]:
        """Unit rays (N, 3) of distorted normalized (x, y), and validity."""

    @abc.abstractmethod
    def _with_intrinsics(self, K: FloatArray, width: int, height: int, fov_deg: float) -> Self:
        """The same lens with other intrinsics and size."""

    # -- public API ---------------------------------------------------------------------------------

    def project(
        self, points_in_camera: ArrayLike, *, inside_image_only: bool = False
    ) -> tuple[FloatArray, BoolArray]:
        """Project points in the camera optical frame onto the image.

        Args:
            points_in_camera: (..., 3) points (x right, y down, z forward).
            inside_image_only: also mark invalid the pixels outside the image (`inside_image`).

        Returns:
            pixels_px: (..., 2) float64 (u, v), NaN where invalid.
            valid: (...,) bool, False for non-finite points, points beyond max_angle_rad of +z
                (for a pinhole also every point with z <= 0) or past the distortion fold.
        """
        points = _as_array(points_in_camera, 3, "points_in_camera")
        lead = points.shape[:-1]
        flat = points.reshape(-1, 3)

        def project_block(block: FloatArray) -> tuple[FloatArray, BoolArray]:
            x, y, valid = self._project_normalized(block[:, 0], block[:, 1], block[:, 2])
            u = self._fx * x + self._cx + (self._skew * y if self._skew else 0.0)
            return np.stack([u, self._fy * y + self._cy], axis=-1), valid

        pixels, valid = _in_chunks(flat, 2, project_block)
        if inside_image_only:
            valid &= self.inside_image(pixels)
        pixels[~valid] = np.nan
        return pixels.reshape(*lead, 2), valid.reshape(lead)

    def unproject(self, pixels_px: ArrayLike) -> tuple[FloatArray, BoolArray]:
        """Unit rays in the camera optical frame of pixels: the inverse of `project`.

        Args:
            pixels_px: (..., 2) pixel coordinates (u, v); they need not be inside the image.

        Returns:
            rays_in_camera: (..., 3) float64 unit vectors, NaN where invalid.
            valid: (...,) bool, False for non-finite pixels, pixels beyond the distorted image of
                max_angle_rad, and pixels where the iterative inverse of the distortion did not
                converge to UNPROJECT_TOLERANCE_PX.
        """
        pixels = _as_array(pixels_px, 2, "pixels_px")
        lead = pixels.shape[:-1]
        flat = pixels.reshape(-1, 2)

        def unproject_block(block: FloatArray) -> tuple[FloatArray, BoolArray]:
            y = (block[:, 1] - self._cy) / self._fy
            x = (block[:, 0] - self._cx - self._skew * y) / self._fx
            return self._unproject_normalized(x, y)

        rays, valid = _in_chunks(flat, 3, unproject_block)
        rays[~valid] = np.nan
        return rays.reshape(*lead, 3), valid.reshape(lead)

    def inside_image(self, pixels_px: ArrayLike) -> BoolArray:
        """(...,) bool: pixels with 0 <= u < width and 0 <= v < height (False for NaN)."""
        pixels = _as_array(pixels_px, 2, "pixels_px")
        u, v = pixels[..., 0], pixels[..., 1]
        return (u >= 0.0) & (u < self.width) & (v >= 0.0) & (v < self.height)

    def scaled(self, factor: float) -> Self:
        """The same camera for the image resized by `factor` (e.g. 0.5 for JPEG reduced decoding).

        Pixel areas scale about the image's top-left corner (pixel centres at integers):
        u' = factor (u + 0.5) - 0.5. Width and height are rounded; the field of view is kept.
        """
        if not (math.isfinite(factor) and factor > 0.0):
            raise ValueError(f"factor: expected a positive finite number, got {factor!r}")
        K = self.K.copy()
        K[:2, :] *= factor
        K[0, 2] += 0.5 * factor - 0.5
        K[1, 2] += 0.5 * factor - 0.5
        K[2] = (0.0, 0.0, 1.0)
        width = max(1, round(self.width * factor))
        height = max(1, round(self.height * factor))
        return self._with_intrinsics(K, width, height, 2.0 * math.degrees(self.max_angle_rad))

    def _default_max_angle(self, limit_rad: float) -> float:
        """Largest angle seen by the image border, plus a margin, within `limit_rad`.

        When part of the border does not unproject (the distortion folds inside the image), the
        lens's own limit is the field of view.
        """
        edge_u = np.linspace(0.0, self.width - 1.0, BORDER_SAMPLES_PER_EDGE)
        edge_v = np.linspace(0.0, self.height - 1.0, BORDER_SAMPLES_PER_EDGE)
        border = np.concatenate(
            [
                np.stack([edge_u, np.zeros_like(edge_u)], axis=-1),
                np.stack([edge_u, np.full_like(edge_u, self.height - 1.0)], axis=-1),
                np.stack([np.zeros_like(edge_v), edge_v], axis=-1),
                np.stack([np.full_like(edge_v, self.width - 1.0), edge_v], axis=-1),
            ]
        )
        self.max_angle_rad = limit_rad
        rays, valid = self.unproject(border)
        if not valid.all():
            return limit_rad
        border_angle = float(np.max(np.arccos(np.clip(rays[:, 2], -1.0, 1.0))))
        return min(border_angle + math.radians(DEFAULT_FOV_MARGIN_DEG), limit_rad)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(K={self.K.tolist()}, D={self.D.tolist()}, width={self.width}, "
            f"height={self.height}, fov_deg={2.0 * math.degrees(self.max_angle_rad):.6g})"
        )


class PinholeCamera(CameraModel):
    """OpenCV's radial-tangential (pinhole) model, as cv2.projectPoints computes it.

    With x' = X / Z, y' = Y / Z, r^2 = x'^2 + y'^2:
        radial = (1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6)
        x'' = x' radial + 2 p1 x' y' + p2 (r^2 + 2 x'^2)
        y'' = y' radial + p1 (r^2 + 2 y'^2) + 2 p2 x' y'
    D holds 0, 4, 5 or 8 coefficients: k1 k2 p1 p2 [k3 [k4 k5 k6]] (missing ones are zero).

    Field of view: points with z <= 0 are always invalid. The fold is the smallest undistorted
    radius where the distortion stops being a local diffeomorphism: det of its Jacobian <= 0 in
    one of FOLD_DIRECTION_SAMPLES directions (without p1, p2 that is d(r radial(r)) / dr <= 0), or
    the rational denominator reaches 0; searched up to PINHOLE_SEARCH_LIMIT_DEG. max_angle_rad is
    fov_deg / 2 when given (fov_deg < 180), else the largest angle of the image border plus
    DEFAULT_FOV_MARGIN_DEG, capped at PINHOLE_MAX_ANGLE_CAP_DEG; both are bounded by the fold.
    """

    def __init__(
        self, K: ArrayLike, D: ArrayLike | None, width: int, height: int, fov_deg: float | None = None
    ) -> None:
        D_array = _validate_distortion(D, PINHOLE_D_LENGTHS)
        super().__init__(K, D_array, width, height)
        coefficients = np.zeros(8)
        coefficients[: D_array.size] = D_array
        self._k1, self._k2, self._p1, self._p2, self._k3, self._k4, self._k5, self._k6 = (
            float(c) for c in coefficients
        )
        self._has_radial = bool(np.any(coefficients[[0, 1, 4, 5, 6, 7]] != 0.0))
        self._has_rational = bool(np.any(coefficients[5:] != 0.0))
        self._has_tangential = self._p1 != 0.0 or self._p2 != 0.0

        angles = np.linspace(0.0, math.radians(PINHOLE_SEARCH_LIMIT_DEG), CURVE_SAMPLES)
        fold_radius = _first_fold(self._regular, np.tan(angles))
        self.fold_angle_rad = math.atan(fold_radius)
        fold_angles = np.linspace(0.0, self.fold_angle_rad, CURVE_SAMPLES)
        # The distorted radius grows without bound towards 90 degrees: seed in arctan(r_d).
        self._inverse = _MonotonicInverse(
            self._distorted_radius, np.tan(fold_angles), self._tolerance_normalized, warp=np.arctan
        )
        if fov_deg is None:
            limit = min(self.fold_angle_rad, math.radians(PINHOLE_MAX_ANGLE_CAP_DEG))
            self.max_angle_rad = self._default_max_angle(limit)
        else:
            if not (math.isfinite(fov_deg) and 0.0 < fov_deg < 180.0):
                raise ValueError(f"fov_deg: a pinhole sees less than 180 degrees, got {fov_deg!r}")
            self.max_angle_rad = min(math.radians(fov_deg) / 2.0, self.fold_angle_rad)

    @property
    def _max_radius(self) -> float:
        """Undistorted normalized radius of max_angle_rad."""
        return math.tan(self.max_angle_rad)

    def _radial_factor(self, s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """radial(s), d radial / ds and the rational denominator, for s = r^2."""
        numerator = 1.0 + s * (self._k1 + s * (self._k2 + s * self._k3))
        d_numerator = self._k1 + s * (2.0 * self._k2 + s * 3.0 * self._k3)
        if not self._has_rational:
            return numerator, d_numerator, np.ones_like(s)
        denominator = 1.0 + s * (self._k4 + s * (self._k5 + s * self._k6))
        d_denominator = self._k4 + s * (2.0 * self._k5 + s * 3.0 * self._k6)
        radial = numerator / denominator
        d_radial = (d_numerator * denominator - numerator * d_denominator) / (denominator * denominator)
        return radial, d_radial, denominator

    def _distorted_radius(self, r: FloatArray) -> tuple[FloatArray, FloatArray]:
        """r radial(r^2) and its derivative in r (tangential terms left out)."""
        s = r * r
        radial, d_radial, _ = self._radial_factor(s)
        return r * radial, radial + 2.0 * s * d_radial

    def _jacobian(
        self, x: FloatArray, y: FloatArray, radial: FloatArray, d_radial: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Entries (a, b, d) of the symmetric Jacobian [[a, b], [b, d]] of the distortion at (x, y)."""
        p1, p2 = self._p1, self._p2
        a = radial + 2.0 * x * x * d_radial + 2.0 * p1 * y + 6.0 * p2 * x
        b = 2.0 * x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y
        d = radial + 2.0 * y * y * d_radial + 6.0 * p1 * y + 2.0 * p2 * x
        return a, b, d

    def _regular(self, r: FloatArray) -> BoolArray:
        """(n,) bool: the distortion is locally invertible and orientation-keeping at radius r.

        det(Jacobian) > 0 in every sampled direction (radial-only: d(r radial)/dr > 0 and
        radial > 0) and a positive rational denominator.
        """
        directions = 1 if not self._has_tangential else FOLD_DIRECTION_SAMPLES
        phi = np.linspace(0.0, 2.0 * math.pi, directions, endpoint=False)
        x = r[:, None] * np.cos(phi)
        y = r[:, None] * np.sin(phi)
        radial, d_radial, denominator = self._radial_factor(x * x + y * y)
        a, b, d = self._jacobian(x, y, radial, d_radial)
        # cast: numpy's stubs type np.all(..., axis=...) as Any
        return cast(BoolArray, np.all((a * d - b * b > 0.0) & (denominator > 0.0), axis=1))

    def _distort(self, x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        if not (self._has_radial or self._has_tangential):
            return x, y
        s = x * x + y * y
        if self._has_radial:
            numerator = 1.0 + s * (self._k1 + s * (self._k2 + s * self._k3))
            if self._has_rational:
                numerator /= 1.0 + s * (self._k4 + s * (self._k5 + s * self._k6))
            xd, yd = x * numerator, y * numerator
        else:
            xd, yd = x.copy(), y.copy()
        if self._has_tangential:
            xy2 = 2.0 * x * y
            xd += self._p1 * xy2 + self._p2 * (s + 2.0 * x * x)
            yd += self._p1 * (s + 2.0 * y * y) + self._p2 * xy2
        return xd, yd

    def _project_normalized(
        self, X: FloatArray, Y: FloatArray, Z: FloatArray
    ) -> tuple[FloatArray, FloatArray, BoolArray]:
        inv_z = 1.0 / Z
        x, y = X * inv_z, Y * inv_z
        # NaN and infinite X or Y fail the radius test; an infinite Z would give x = 0.
        valid = (Z > 0.0) & np.isfinite(Z) & (x * x + y * y <= self._max_radius * self._max_radius)
        xd, yd = self._distort(x, y)
        return xd, yd, valid

    def _radial_seed(self, xd: FloatArray, yd: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Table inverse of the radial part along the pixel's direction (NaN and far pixels: 0)."""
        r_distorted = np.sqrt(xd * xd + yd * yd)
        r = self._inverse.seed(np.where(r_distorted <= self._inverse.y_max, r_distorted, 0.0))
        ratio = np.divide(r, r_distorted, out=np.ones_like(r), where=r_distorted > 0.0)
        return xd * ratio, yd * ratio

    def _unproject_normalized(self, xd: FloatArray, yd: FloatArray) -> tuple[FloatArray, BoolArray]:
        if self._has_tangential:
            # Seed: radial inverse, redone after removing the tangential shift at the last guess
            # (a cheap fixed point); 2-D Newton then converges in one or two steps.
            x, y = self._radial_seed(xd, yd)
            for _ in range(TANGENTIAL_SEED_STEPS):
                xy2 = 2.0 * x * y
                s = x * x + y * y
                x, y = self._radial_seed(
                    xd - self._p1 * xy2 - self._p2 * (s + 2.0 * x * x),
                    yd - self._p1 * (s + 2.0 * y * y) - self._p2 * xy2,
                )
            x, y, valid = self._newton_tangential(xd, yd, x, y)
        elif self._has_radial:
            # Radial only: the solution lies along the pixel's direction, a 1-D problem.
            r_distorted = np.sqrt(xd * xd + yd * yd)
            r, valid = self._inverse(r_distorted)
            ratio = np.divide(r, r_distorted, out=np.ones_like(r), where=r_distorted > 0.0)
            x, y = xd * ratio, yd * ratio
        else:
            x, y = xd, yd
            valid = np.isfinite(x) & np.isfinite(y)
        valid &= x * x + y * y <= self._max_radius * self._max_radius
        norm = np.sqrt(x * x + y * y + 1.0)
        rays = np.empty((x.shape[0], 3))
        rays[:, 0] = x / norm
        rays[:, 1] = y / norm
        rays[:, 2] = 1.0 / norm
        return rays, valid

    def _newton_tangential(
        self, xd: FloatArray, yd: FloatArray, x: FloatArray, y: FloatArray
    ) -> tuple[FloatArray, FloatArray, BoolArray]:
        """2-D Newton on distort(x, y) = (xd, yd), seeded by the radial-only solution."""
        p1, p2 = self._p1, self._p2
        target_ok = np.isfinite(xd) & np.isfinite(yd)
        xd = np.where(target_ok, xd, 0.0)
        yd = np.where(target_ok, yd, 0.0)
        x = np.where(target_ok & np.isfinite(x), x, 0.0)
        y = np.where(target_ok & np.isfinite(y), y, 0.0)
        tolerance_sq = self._tolerance_normalized * self._tolerance_normalized
        for iteration in range(NEWTON_MAX_ITERATIONS_2D + 1):
            s = x * x + y * y
            radial, d_radial, _ = self._radial_factor(s)
            xy = x * y
            ex = x * radial + 2.0 * p1 * xy + p2 * (s + 2.0 * x * x) - xd
            ey = y * radial + p1 * (s + 2.0 * y * y) + 2.0 * p2 * xy - yd
            converged = ex * ex + ey * ey <= tolerance_sq
            if iteration == NEWTON_MAX_ITERATIONS_2D or converged.all():
                break
            a, b, d = self._jacobian(x, y, radial, d_radial)
            det = a * d - b * b
            inv_det = np.divide(1.0, det, out=np.zeros_like(det), where=det > 0.0)
            x = x - (d * ex - b * ey) * inv_det
            y = y - (a * ey - b * ex) * inv_det
        return x, y, converged & target_ok

    def _with_intrinsics(self, K: FloatArray, width: int, height: int, fov_deg: float) -> Self:
        return type(self)(K, self.D, width, height, fov_deg=fov_deg)


class FisheyeCamera(CameraModel):
    """OpenCV's equidistant fisheye model, as cv2.fisheye.projectPoints computes it.

    theta is the angle between the ray and +z, theta_d = theta (1 + k1 theta^2 + k2 theta^4 +
    k3 theta^6 + k4 theta^8), and the distorted normalized point is theta_d along the ray's
    direction in the image plane. Unlike OpenCV (which uses atan(r) of X/Z, r) theta comes from
    atan2(hypot(X, Y), Z), so rays with z <= 0 project correctly when the lens sees them.

    Field of view: the fold is the first theta where d theta_d / d theta <= 0 (searched up to
    180 deg). max_angle_rad is fov_deg / 2 when given, else the smallest of the fold, the angle
    of the image border pixel farthest from the principal point plus DEFAULT_FOV_MARGIN_DEG, and
    FISHEYE_MAX_ANGLE_CAP_DEG; it never exceeds the fold.
    """

    def __init__(
        self, K: ArrayLike, D: ArrayLike, width: int, height: int, fov_deg: float | None = None
    ) -> None:
        super().__init__(K, _validate_distortion(D, (FISHEYE_D_LENGTH,)), width, height)
        self._k1, self._k2, self._k3, self._k4 = (float(c) for c in self.D)
        angles = np.linspace(0.0, math.radians(FISHEYE_SEARCH_LIMIT_DEG), CURVE_SAMPLES)
        self.fold_angle_rad = _first_fold(lambda t: self._theta_d(t)[1] > 0.0, angles)
        self._inverse = _MonotonicInverse(
            self._theta_d, np.linspace(0.0, self.fold_angle_rad, CURVE_SAMPLES), self._tolerance_normalized
        )
        if fov_deg is None:
            limit = min(self.fold_angle_rad, math.radians(FISHEYE_MAX_ANGLE_CAP_DEG))
            self.max_angle_rad = self._default_max_angle(limit)
        else:
            if not (math.isfinite(fov_deg) and 0.0 < fov_deg <= 2.0 * FISHEYE_SEARCH_LIMIT_DEG):
                raise ValueError(f"fov_deg: expected a number in (0, 360], got {fov_deg!r}")
            self.max_angle_rad = min(math.radians(fov_deg) / 2.0, self.fold_angle_rad)

    def _theta_d(self, theta: FloatArray) -> tuple[FloatArray, FloatArray]:
        """theta_d(theta) and its derivative."""
        t2 = theta * theta
        polynomial = 1.0 + t2 * (self._k1 + t2 * (self._k2 + t2 * (self._k3 + t2 * self._k4)))
        slope = 1.0 + t2 * (
            3.0 * self._k1 + t2 * (5.0 * self._k2 + t2 * (7.0 * self._k3 + t2 * 9.0 * self._k4))
        )
        return theta * polynomial, slope

    def _project_normalized(
        self, X: FloatArray, Y: FloatArray, Z: FloatArray
    ) -> tuple[FloatArray, FloatArray, BoolArray]:
        rho = np.sqrt(X * X + Y * Y)
        theta = np.arctan2(rho, Z)
        # rho = Z = 0 (the camera centre) has no direction; arctan2 would call it the optical axis.
        valid = np.isfinite(rho) & np.isfinite(Z) & (theta <= self.max_angle_rad) & ((rho > 0.0) | (Z > 0.0))
        t2 = theta * theta
        theta_d = theta * (1.0 + t2 * (self._k1 + t2 * (self._k2 + t2 * (self._k3 + t2 * self._k4))))
        # On the axis theta_d / rho tends to 1 / Z (as OpenCV's cdist = 1 for tiny r).
        scale = np.where(rho > 0.0, theta_d / rho, 1.0 / Z)
        return X * scale, Y * scale, valid

    def _unproject_normalized(self, xd: FloatArray, yd: FloatArray) -> tuple[FloatArray, BoolArray]:
        theta_d = np.sqrt(xd * xd + yd * yd)
        theta, valid = self._inverse(theta_d)
        valid &= theta <= self.max_angle_rad
        sin_theta = np.sin(theta)
        scale = np.divide(sin_theta, theta_d, out=np.ones_like(theta_d), where=theta_d > 0.0)
        rays = np.empty((theta.shape[0], 3))
        rays[:, 0] = xd * scale
        rays[:, 1] = yd * scale
        rays[:, 2] = np.cos(theta)
        return rays, valid

    def _with_intrinsics(self, K: FloatArray, width: int, height: int, fov_deg: float) -> Self:
        return type(self)(K, self.D, width, height, fov_deg=fov_deg)


def make_camera(
    model: Literal["pinhole", "fisheye"],
    K: ArrayLike,
    D: ArrayLike | None,
    width: int,
    height: int,
    fov_deg: float | None = None,
) -> CameraModel:
    """A camera model by name; raises ValueError naming the offending parameter."""
    if model == "pinhole":
        return PinholeCamera(K, D, width, height, fov_deg=fov_deg)
    if model == "fisheye":
        if D is None:
            raise ValueError(f"D: the fisheye model needs {FISHEYE_D_LENGTH} coefficients, got None")
        return FisheyeCamera(K, D, width, height, fov_deg=fov_deg)
    raise ValueError(f"model: expected 'pinhole' or 'fisheye', got {model!r}")
