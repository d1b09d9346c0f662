"""The vehicle configuration: bodies, hitch, cameras, IMUs, visual-estimator pairs and the BEV grid.

One YAML file per vehicle (see deploy/vehicles/README.md for every field). All positions are in
metres in FLU body frames (x forward, y left, z up); camera rotations map the camera's optical
frame (x right, y down, z forward) into its body frame. The shipped vehicles are package data
(`hitchview/config/vehicles/<name>.yaml`); `resolve_vehicle` turns a path or a shipped name into a file.
"""

from __future__ import annotations

import math
from collections import Counter
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from hitchview.config.validation import describe_validation_error, read_yaml
from hitchview.core.vocabulary import J1939_MAX_SOURCE_ADDRESS, BodyName
from hitchview.errors import ConfigError
from hitchview.geometry.rotations import (
    R_body_from_optical,
    is_rotation,
    matrix_from_rpy_deg,
)
from hitchview.geometry.transforms import make_transform, translation

SCHEMA_VERSION = 1
# The shipped vehicle files: package data, `<name>.yaml` in the `vehicles` folder beside this module.
SHIPPED_VEHICLES_PACKAGE = "hitchview.config"
SHIPPED_VEHICLES_FOLDER = "vehicles"
VEHICLE_FILE_SUFFIX = ".yaml"
# Shipped names the commands and tests default to.
SIM_VEHICLE_NAME = "sim-tractor-trailer"
WHEEL_LOADER_NAME = "wheel-loader"
# Larger BEV grids cost more than a frame budget and are certainly a units mistake.
MAX_BEV_SIDE_PX = 4096
# Tolerance on R.T @ R == I for a configured rotation: hand-typed matrices carry ~7 digits.
CONFIG_ROTATION_TOLERANCE = 1e-5
# OpenCV distortion vector lengths: rad-tan (k1 k2 p1 p2 [k3 [k4 k5 k6]]), equidistant fisheye (k1..k4).
PINHOLE_D_LENGTHS = (0, 4, 5, 8)
FISHEYE_D_LENGTHS = (4,)

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]
CameraId = Annotated[str, Field(pattern=r"^[A-Za-z0-9_-]+$", min_length=1, max_length=32)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class FootprintConfig(_Model):
    """A body's outline in its own frame (metres), drawn on the BEV."""

    x_min_m: float
    x_max_m: float
    y_min_m: float
    y_max_m: float

    @model_validator(mode="after")
    def _ordered(self) -> FootprintConfig:
        if not (self.x_min_m < self.x_max_m and self.y_min_m < self.y_max_m):
            raise ValueError("expected x_min_m < x_max_m and y_min_m < y_max_m")
        return self

    @property
    def corners_in_body(self) -> NDArray[np.float64]:
        """(4, 3) the outline's corners on the body's ground (z = 0), front left first, clockwise."""
        return np.array(
            [
                [self.x_max_m, self.y_max_m, 0.0],
                [self.x_max_m, self.y_min_m, 0.0],
                [self.x_min_m, self.y_min_m, 0.0],
                [self.x_min_m, self.y_max_m, 0.0],
            ]
        )


class BodyConfig(_Model):
    footprint: FootprintConfig


class BodiesConfig(_Model):
    tractor: BodyConfig
    trailer: BodyConfig


class HitchConfig(_Model):
    """The hitch is a rigid offset on the tractor (tractor's orientation) and the trailer's pivot."""

    position_in_tractor_m: Vec3
    trailer_origin_in_hitch_m: Vec3


class CameraConfig(_Model):
    """One camera. Orientation: yaw_deg + pitch_down_deg (+ roll_deg), or a full `rotation`."""

    id: CameraId
    body: BodyName
    position_m: Vec3
    yaw_deg: float | None = None
    pitch_down_deg: float | None = None
    roll_deg: float = 0.0
    rotation: Mat3 | None = None
    model: Literal["pinhole", "fisheye"]
    width: int = Field(gt=0)
    height: int = Field(gt=0)
    K: Mat3
    D: tuple[float, ...] = ()
    fov_deg: float | None = Field(default=None, gt=0.0, le=360.0)

    @field_validator("rotation")
    @classmethod
    def _orthonormal(cls, value: Mat3 | None) -> Mat3 | None:
        if value is not None and not is_rotation(np.array(value), tol=CONFIG_ROTATION_TOLERANCE):
            raise ValueError("expected an orthonormal 3x3 rotation with determinant +1")
        return value

    @field_validator("K")
    @classmethod
    def _intrinsics(cls, value: Mat3) -> Mat3:
        K = np.array(value)
        if not (K[0, 0] > 0 and K[1, 1] > 0 and np.allclose(K[2], [0.0, 0.0, 1.0]) and K[1, 0] == 0):
            raise ValueError("expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")
        return value

    @model_validator(mode="after")
    def _consistent(self) -> CameraConfig:
        has_angles = self.yaw_deg is not None or self.pitch_down_deg is not None
        if self.rotation is not None and has_angles:
            raise ValueError("give either rotation or yaw_deg/pitch_down_deg, not both")
        if self.rotation is None and (self.yaw_deg is None or self.pitch_down_deg is None):
            raise ValueError("expected yaw_deg and pitch_down_deg (or a full rotation)")
        lengths = PINHOLE_D_LENGTHS if self.model == "pinhole" else FISHEYE_D_LENGTHS
        if len(self.D) not in lengths:
            raise ValueError(f"D: expected {' or '.join(map(str, lengths))} coefficients for {self.model}")
        return self

    @cached_property
    def R_body_from_camera(self) -> NDArray[np.float64]:
        """Rotation of the optical frame (RDF) into the body frame (FLU), 3x3."""
        if self.rotation is not None:
            return np.array(self.rotation, dtype=np.float64)
        assert self.yaw_deg is not None and self.pitch_down_deg is not None
        return R_body_from_optical(self.yaw_deg, self.pitch_down_deg, self.roll_deg)

    @cached_property
    def T_body_from_camera(self) -> NDArray[np.float64]:
        """4x4 transform of camera optical coordinates into the camera's body frame."""
        return make_transform(self.R_body_from_camera, self.position_m)

    @property
    def K_matrix(self) -> NDArray[np.float64]:
        return np.array(self.K, dtype=np.float64)

    @property
    def D_vector(self) -> NDArray[np.float64]:
        return np.array(self.D, dtype=np.float64)


class ImuConfig(_Model):
    """An IMU on a body, identified on the CAN bus by its J1939 source address."""

    body: BodyName
    source_address: int = Field(ge=0, le=J1939_MAX_SOURCE_ADDRESS)
    mounting_rpy_deg: Vec3 = (0.0, 0.0, 0.0)

    @cached_property
    def R_body_from_imu(self) -> NDArray[np.float64]:
        return matrix_from_rpy_deg(*self.mounting_rpy_deg)


class VisualPairConfig(_Model):
    """Two cameras, one per body, that see the same ground: the visual articulation estimator's input."""

    name: str
    tractor_camera: CameraId
    trailer_camera: CameraId


class BevGridConfig(_Model):
    """The metric BEV grid in the `bev` frame: image up = forward (+x), image right = right (-y)."""

    forward_m: tuple[float, float]
    left_m: tuple[float, float]
    m_per_px: float = Field(gt=0.0)

    @model_validator(mode="after")
    def _size(self) -> BevGridConfig:
        for name, (lo, hi) in (("forward_m", self.forward_m), ("left_m", self.left_m)):
            if not lo < hi:
                raise ValueError(f"{name}: expected [min, max] with min < max, got [{lo}, {hi}]")
        if max(self.width, self.height) > MAX_BEV_SIDE_PX:
            raise ValueError(
                f"grid of {self.width}x{self.height} px exceeds {MAX_BEV_SIDE_PX}x{MAX_BEV_SIDE_PX} px: "
                "expected a larger m_per_px or smaller extents"
            )
        return self

    @property
    def width(self) -> int:
        return math.ceil((self.left_m[1] - self.left_m[0]) / self.m_per_px - 1e-9)

    @property
    def height(self) -> int:
        return math.ceil((self.forward_m[1] - self.forward_m[0]) / self.m_per_px - 1e-9)

    @property
    def T_pix_from_bev(self) -> NDArray[np.float64]:
        """3x3: bev-frame (x, y, 1) in metres to (column, row, 1) in pixels.

        Pixel (c, r) is centred on integer coordinates (OpenCV's convention), so the grid's edges
        sit half a pixel outside the first and last pixel centres (eqs. 3.38-3.39, axes as above).
        """
        s = 1.0 / self.m_per_px
        return np.array(
            [
                [0.0, -s, self.left_m[1] * s - 0.5],
                [-s, 0.0, self.forward_m[1] * s - 0.5],
                [0.0, 0.0, 1.0],
            ]
        )


class VehicleConfig(_Model):
    schema_version: Literal[1]
    name: str
    bodies: BodiesConfig
    hitch: HitchConfig
    cameras: tuple[CameraConfig, ...] = Field(min_length=1)
    imus: tuple[ImuConfig, ...] = ()
    visual_pairs: tuple[VisualPairConfig, ...] = ()
    bev: BevGridConfig

    @model_validator(mode="after")
    def _references(self) -> VehicleConfig:
        duplicates = [cam_id for cam_id, n in Counter(c.id for c in self.cameras).items() if n > 1]
        if duplicates:
            raise ValueError(f"cameras: duplicate camera id {duplicates[0]!r}: expected unique ids")
        addresses = [imu.source_address for imu in self.imus]
        if len(set(addresses)) != len(addresses):
            raise ValueError("imus: duplicate source_address: expected one address per IMU")
        bodies = {c.id: c.body for c in self.cameras}
        for pair in self.visual_pairs:
            for field, body in (("tractor_camera", "tractor"), ("trailer_camera", "trailer")):
                cam_id = getattr(pair, field)
                if bodies.get(cam_id) != body:
                    raise ValueError(
                        f"visual_pairs[{pair.name}].{field}: expected the id of a {body} camera, "
                        f"got {cam_id!r}"
                    )
        return self

    def camera(self, cam_id: str) -> CameraConfig:
        for cam in self.cameras:
            if cam.id == cam_id:
                return cam
        raise KeyError(f"no camera {cam_id!r} in vehicle {self.name!r}")

    @property
    def T_tractor_from_hitch(self) -> NDArray[np.float64]:
        return translation(self.hitch.position_in_tractor_m)

    @property
    def T_hitch_from_trailer(self) -> NDArray[np.float64]:
        """At zero articulation; the articulation rotates the trailer about the hitch."""
        return translation(self.hitch.trailer_origin_in_hitch_m)

    def imu_for(self, body: BodyName) -> ImuConfig | None:
        return next((imu for imu in self.imus if imu.body == body), None)


def parse_vehicle(data: Any, source: str = "<vehicle>") -> VehicleConfig:
    """Validate a parsed YAML/JSON document; errors name `source` and the field."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a mapping at the top level")
    try:
        return VehicleConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{source}: {describe_validation_error(exc, data)}") from None


def shipped_vehicles_dir() -> Path:
    """The folder of the vehicle files shipped in the package (a source tree or an installed wheel)."""
    # Wheels install unpacked, so the package's resources are plain files that a Path can name.
    return Path(str(resources.files(SHIPPED_VEHICLES_PACKAGE) / SHIPPED_VEHICLES_FOLDER))


def shipped_vehicle_names() -> tuple[str, ...]:
    """The names `resolve_vehicle` accepts besides paths, e.g. ('sim-tractor-trailer', 'wheel-loader')."""
    return tuple(sorted(path.stem for path in shipped_vehicles_dir().glob(f"*{VEHICLE_FILE_SUFFIX}")))


def resolve_vehicle(reference: str | Path) -> Path:
    """The vehicle file a reference names: an existing path, else a shipped vehicle's name.

    A name is a bare file name (no folder, not even `./`), with or without `.yaml`: `wheel-loader`
    and `wheel-loader.yaml` both name the shipped wheel loader, unless a file of that name exists.
    ConfigError (one line naming the reference and listing the shipped names) for anything else.
    """
    path = Path(reference)
    if path.exists():
        return path
    if path.name == str(reference):
        name = path.name.removesuffix(VEHICLE_FILE_SUFFIX)
        shipped = shipped_vehicles_dir() / f"{name}{VEHICLE_FILE_SUFFIX}"
        if shipped.is_file():
            return shipped
    names = shipped_vehicle_names()
    choices = (
        f"one of {', '.join(names)}" if names else f"a name shipped in {shipped_vehicles_dir()} (none is)"
    )
    raise ConfigError(
        f"{reference}: cannot read vehicle file: no such file and no shipped vehicle of that name "
        f"(expected a path to a vehicle YAML file or {choices})"
    )


def load_vehicle(reference: str | Path) -> VehicleConfig:
    """Load and validate a vehicle file, given its path or a shipped name (see `resolve_vehicle`)."""
    path = resolve_vehicle(reference)
    return parse_vehicle(read_yaml(path, "vehicle file", "a mapping (the vehicle file's fields)"), str(path))


def vehicle_to_json(vehicle: VehicleConfig) -> dict[str, Any]:
    """The `hitchview vehicle show --json` object: matrices as nested lists, row-major."""
    return {
        "name": vehicle.name,
        "T_tractor_from_hitch": vehicle.T_tractor_from_hitch.tolist(),
        "T_hitch_from_trailer": vehicle.T_hitch_from_trailer.tolist(),
        "cameras": [
            {
                "id": cam.id,
                "frame": cam.body,
                "model": cam.model,
                "width": cam.width,
                "height": cam.height,
                "K": cam.K_matrix.tolist(),
                "D": list(cam.D),
                "T_frame_from_camera": cam.T_body_from_camera.tolist(),
            }
            for cam in vehicle.cameras
        ],
        "imus": [
            {
                "frame": imu.body,
                "source_address": imu.source_address,
                "R_frame_from_imu": imu.R_body_from_imu.tolist(),
            }
            for imu in vehicle.imus
        ],
        "visual_pairs": [pair.model_dump() for pair in vehicle.visual_pairs],
        "bev": {
            "frame": "bev",
            "forward_m": list(vehicle.bev.forward_m),
            "left_m": list(vehicle.bev.left_m),
            "m_per_px": vehicle.bev.m_per_px,
            "width": vehicle.bev.width,
            "height": vehicle.bev.height,
            "T_pix_from_bev": vehicle.bev.T_pix_from_bev.tolist(),
        },
    }
