"""The key-expression layout: every key the stack uses, its one schema, rate and publisher.

All keys live under `hitchview/<vehicle>/`; `<vehicle>` names one articulated vehicle, so several can
share a router and one recording. One schema per key expression: `schema_for_key` maps any
concrete key (or a key with `*` in place of a parameter) to the class its payloads decode as.
Liveliness tokens (`alive/<service>`) are not data keys: zenoh keeps them apart from samples, they
carry no payload and so no schema (`LIVELINESS_SPECS`; `schema_for_key` refuses them).
The table in schemas/README.md is `markdown_table()` (a test keeps them equal).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from google.protobuf.message import Message

from hitchview.core.vocabulary import BODIES
from hitchview.msgs import codec

__all__ = [
    "BODIES",
    "KEY_SPECS",
    "LIVELINESS_SPECS",
    "ROOT",
    "KeySpec",
    "LivelinessSpec",
    "alive",
    "all_keys",
    "articulation_visual",
    "bev_image",
    "bev_metadata",
    "camera_calibration",
    "camera_image",
    "can_frames",
    "find_spec",
    "health",
    "imu_orientation",
    "is_concrete",
    "is_liveliness",
    "log",
    "markdown_table",
    "orientation_fused",
    "schema_for_key",
    "schema_name_for_key",
    "tf",
    "truth_bev_image",
    "truth_tf",
]

ROOT = "hitchview"
# One key chunk: no '/', and none of zenoh's reserved '*', '$', '?', '#'.
_CHUNK_RE = re.compile(r"^[A-Za-z0-9_.\-]+$")
_PARAM_RE = re.compile(r"^\{(\w+)\}$")
# Stands for "any value" of one parameter in subscriptions.
WILDCARD = "*"


@dataclass(frozen=True)
class _Pattern:
    """A key expression of the layout: chunks joined by '/', parameters in braces."""

    pattern: str

    @property
    def chunks(self) -> tuple[str, ...]:
        return tuple(self.pattern.split("/"))

    @property
    def params(self) -> tuple[str, ...]:
        return tuple(m.group(1) for c in self.chunks if (m := _PARAM_RE.match(c)))

    def key(self, **values: str) -> str:
        """The key with parameters filled in; a value may be '*' (subscriptions). ValueError if invalid."""
        missing = set(self.params) - set(values)
        extra = set(values) - set(self.params)
        if missing or extra:
            raise ValueError(f"key {self.pattern!r} takes {self.params}, got {tuple(values)}")
        out = []
        for chunk in self.chunks:
            if m := _PARAM_RE.match(chunk):
                name = m.group(1)
                value = values[name]
                if not _param_ok(name, value, allow_wildcard=True):
                    raise ValueError(f"key {self.pattern!r}: invalid {name} {value!r}")
                out.append(value)
            else:
                out.append(chunk)
        return "/".join(out)

    def matches(self, key: str) -> bool:
        """Whether `key` is this pattern with every parameter a valid value or '*'."""
        chunks = key.split("/")
        if len(chunks) != len(self.chunks):
            return False
        for pattern_chunk, chunk in zip(self.chunks, chunks, strict=True):
            if m := _PARAM_RE.match(pattern_chunk):
                if not _param_ok(m.group(1), chunk, allow_wildcard=True):
                    return False
            elif pattern_chunk != chunk:
                return False
        return True


@dataclass(frozen=True)
class KeySpec(_Pattern):
    """One data key of the layout.

    pattern: e.g. "hitchview/{vehicle}/imu/{body}/orientation". schema: protobuf full name of the
    payload. rate: nominal publication rate. publisher: who puts it.
    """

    schema: str
    rate: str
    publisher: str


@dataclass(frozen=True)
class LivelinessSpec(_Pattern):
    """One liveliness token of the layout: present while its holder runs, no payload, no schema."""

    meaning: str
    publisher: str


def _param_ok(name: str, value: str, *, allow_wildcard: bool) -> bool:
    if value == WILDCARD:
        return allow_wildcard
    if name == "body":
        return value in BODIES
    return bool(_CHUNK_RE.match(value))


_V = f"{ROOT}/{{vehicle}}"
_CAMERA_AGENTS = "camera agents cam1..cam6"
_EVERY_SERVICE = "every service"

CAMERA_IMAGE = KeySpec(f"{_V}/camera/{{cam_id}}/image", "foxglove.CompressedImage", "15 Hz", _CAMERA_AGENTS)
CAMERA_CALIBRATION = KeySpec(
    f"{_V}/camera/{{cam_id}}/calibration", "foxglove.CameraCalibration", "1 Hz", _CAMERA_AGENTS
)
CAN_FRAMES = KeySpec(
    f"{_V}/can/{{bus}}/frames", "hitchview.v1.CanFrameBatch", "100 Hz (10 ms batches)", "can-gateway"
)
IMU_ORIENTATION = KeySpec(
    f"{_V}/imu/{{body}}/orientation",
    "hitchview.v1.ImuOrientation",
    "as the IMU sends (10-100 Hz)",
    "can-gateway",
)
ARTICULATION_VISUAL = KeySpec(
    f"{_V}/articulation/visual", "hitchview.v1.ArticulationEstimate", "5 Hz", "visual-estimator"
)
ORIENTATION_FUSED = KeySpec(
    f"{_V}/orientation/fused", "hitchview.v1.FusedOrientation", "50 Hz", "orientation-fusion"
)
BEV_IMAGE = KeySpec(f"{_V}/bev/image", "foxglove.CompressedImage", "15 Hz", "bev-renderer")
BEV_METADATA = KeySpec(f"{_V}/bev/metadata", "hitchview.v1.BevFrameMetadata", "15 Hz", "bev-renderer")
TF = KeySpec(
    f"{_V}/tf",
    "foxglove.FrameTransforms",
    "50 Hz",
    "orientation-fusion (bev->tractor->hitch->trailer, each fused update); "
    "camera agents (body->`<cam_id>_optical`, 1 Hz)",
)
HEALTH = KeySpec(f"{_V}/health/{{service}}", "hitchview.v1.ServiceHealth", "1 Hz", _EVERY_SERVICE)
LOG = KeySpec(f"{_V}/log/{{service}}", "foxglove.Log", "on event", _EVERY_SERVICE)
TRUTH_TF = KeySpec(
    f"{_V}/truth/tf",
    "foxglove.FrameTransforms",
    "per camera frame",
    "simulator (ground truth: world->bev->tractor->trailer)",
)
TRUTH_BEV_IMAGE = KeySpec(
    f"{_V}/truth/bev/image",
    "foxglove.CompressedImage",
    "per camera frame",
    "simulator (ground-truth BEV, PNG, alpha = ground mask)",
)

ALIVE = LivelinessSpec(
    f"{_V}/alive/{{service}}", "liveliness token: present while the service runs", _EVERY_SERVICE
)

KEY_SPECS: tuple[KeySpec, ...] = (
    CAMERA_IMAGE,
    CAMERA_CALIBRATION,
    CAN_FRAMES,
    IMU_ORIENTATION,
    ARTICULATION_VISUAL,
    ORIENTATION_FUSED,
    BEV_IMAGE,
    BEV_METADATA,
    TF,
    HEALTH,
    LOG,
    TRUTH_TF,
    TRUTH_BEV_IMAGE,
)
LIVELINESS_SPECS: tuple[LivelinessSpec, ...] = (ALIVE,)


def camera_image(vehicle: str, cam_id: str) -> str:
    """`hitchview/<vehicle>/camera/<cam_id>/image`: foxglove.CompressedImage (cam_id cam1..cam6)."""
    return CAMERA_IMAGE.key(vehicle=vehicle, cam_id=cam_id)


def camera_calibration(vehicle: str, cam_id: str) -> str:
    """`hitchview/<vehicle>/camera/<cam_id>/calibration`: foxglove.CameraCalibration."""
    return CAMERA_CALIBRATION.key(vehicle=vehicle, cam_id=cam_id)


def can_frames(vehicle: str, bus: str) -> str:
    """`hitchview/<vehicle>/can/<bus>/frames`: hitchview.v1.CanFrameBatch (bus e.g. "can0")."""
    return CAN_FRAMES.key(vehicle=vehicle, bus=bus)


def imu_orientation(vehicle: str, body: str) -> str:
    """`hitchview/<vehicle>/imu/<body>/orientation`: hitchview.v1.ImuOrientation (body tractor|trailer)."""
    return IMU_ORIENTATION.key(vehicle=vehicle, body=body)


def articulation_visual(vehicle: str) -> str:
    """`hitchview/<vehicle>/articulation/visual`: hitchview.v1.ArticulationEstimate."""
    return ARTICULATION_VISUAL.key(vehicle=vehicle)


def orientation_fused(vehicle: str) -> str:
    """`hitchview/<vehicle>/orientation/fused`: hitchview.v1.FusedOrientation."""
    return ORIENTATION_FUSED.key(vehicle=vehicle)


def bev_image(vehicle: str) -> str:
    """`hitchview/<vehicle>/bev/image`: foxglove.CompressedImage, frame_id "bev"."""
    return BEV_IMAGE.key(vehicle=vehicle)


def bev_metadata(vehicle: str) -> str:
    """`hitchview/<vehicle>/bev/metadata`: hitchview.v1.BevFrameMetadata (same stamp as the image)."""
    return BEV_METADATA.key(vehicle=vehicle)


def tf(vehicle: str) -> str:
    """`hitchview/<vehicle>/tf`: foxglove.FrameTransforms."""
    return TF.key(vehicle=vehicle)


def health(vehicle: str, service: str) -> str:
    """`hitchview/<vehicle>/health/<service>`: hitchview.v1.ServiceHealth."""
    return HEALTH.key(vehicle=vehicle, service=service)


def log(vehicle: str, service: str) -> str:
    """`hitchview/<vehicle>/log/<service>`: foxglove.Log."""
    return LOG.key(vehicle=vehicle, service=service)


def alive(vehicle: str, service: str) -> str:
    """`hitchview/<vehicle>/alive/<service>`: the service's liveliness token (no payload, no schema)."""
    return ALIVE.key(vehicle=vehicle, service=service)


def truth_tf(vehicle: str) -> str:
    """`hitchview/<vehicle>/truth/tf`: foxglove.FrameTransforms, the simulator's true poses."""
    return TRUTH_TF.key(vehicle=vehicle)


def truth_bev_image(vehicle: str) -> str:
    """`hitchview/<vehicle>/truth/bev/image`: foxglove.CompressedImage (PNG, BGRA), frame_id "bev"."""
    return TRUTH_BEV_IMAGE.key(vehicle=vehicle)


def all_keys(vehicle: str = WILDCARD) -> str:
    """Subscription to every key of `vehicle` (the recorder's): `hitchview/<vehicle>/**`."""
    if not _param_ok("vehicle", vehicle, allow_wildcard=True):
        raise ValueError(f"invalid vehicle {vehicle!r}")
    return f"{ROOT}/{vehicle}/**"


def is_concrete(key: str) -> bool:
    """True when `key` has no wildcard chunk (a key one can publish on)."""
    return all(chunk not in (WILDCARD, "**") for chunk in key.split("/"))


def is_liveliness(key: str) -> bool:
    """Whether `key` is a liveliness token of the layout (e.g. `alive/<service>`)."""
    return any(spec.matches(key) for spec in LIVELINESS_SPECS)


def find_spec(key: str) -> KeySpec:
    """The data key `key` belongs to; KeyError naming the key when it is not one (or a liveliness token)."""
    for spec in KEY_SPECS:
        if spec.matches(key):
            return spec
    if is_liveliness(key):
        raise KeyError(f"key {key!r} is a liveliness token: it carries no samples and no schema")
    raise KeyError(f"key {key!r} is not in the hitchview key layout (see schemas/README.md)")


def schema_name_for_key(key: str) -> str:
    """Protobuf full name of the schema `key` carries; KeyError when the key is not in the layout."""
    return find_spec(key).schema


def schema_for_key(key: str) -> type[Message]:
    """Message class of the schema `key` carries; KeyError when the key is not in the layout."""
    return codec.schema_class(schema_name_for_key(key))


def markdown_table() -> str:
    """The layout as a markdown table (the one in schemas/README.md), ending in a newline."""
    rows = ["| Key | Schema | Rate | Published by |", "| --- | --- | --- | --- |"]
    for spec in KEY_SPECS:
        pattern = spec.pattern.replace("{", "<").replace("}", ">")
        rows.append(f"| `{pattern}` | `{spec.schema}` | {spec.rate} | {spec.publisher} |")
    rows.append(f"| `{ROOT}/<vehicle>/**` | (all of the above) | | recorder subscribes to all |")
    for liveliness in LIVELINESS_SPECS:
        pattern = liveliness.pattern.replace("{", "<").replace("}", ">")
        rows.append(f"| `{pattern}` | (no payload) | {liveliness.meaning} | {liveliness.publisher} |")
    return "\n".join(rows) + "\n"
