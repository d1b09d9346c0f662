"""J1939 identifiers and the IMU orientation decoder (VDS + VDS2 into FLU `ImuSample`s).

The message layouts are documented in `imu.dbc` beside this module (the source of truth, see
`deploy/j1939/README.md`); this module decodes the few signals HitchView needs directly from the
bytes because that is what lets it check the raw not-available ranges, and tests check it agrees with
cantools on random frames (`hitchview.can.dbc`).

Conventions (../shared/conventions.md, "J1939"):
- 29-bit identifier: priority (3 bits) | data page (2: EDP, DP) | PF (8) | PS (8) | SA (8). PS is part
  of the PGN only when PF >= 240 (PDU2, broadcast); otherwise it is a destination address.
- J1939 angles are SAE J670 (x forward, y right, z down). Into FLU: yaw_deg = -bearing wrapped to
  (-180, 180], pitch_deg = -pitch_j1939, roll_deg = roll_j1939.
- Raw 2-byte values 0xFB00-0xFFFF and 3-byte values 0xFB0000-0xFFFFFF are error / not available.
- Each IMU is named by its source address; its mounting rotation R_body_from_imu turns the sensor's
  orientation into the body's: R_world_from_body = R_world_from_imu @ R_body_from_imu.T.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import can
import numpy as np
from numpy.typing import ArrayLike, NDArray

from hitchview.core.samples import ImuSample
from hitchview.core.vocabulary import (
    BODIES,
    J1939_GLOBAL_ADDRESS,
    J1939_MAX_SOURCE_ADDRESS,
    NS_PER_US,
    US_PER_S,
    BodyName,
)
from hitchview.errors import ConfigError, DecodeError
from hitchview.geometry.rotations import (
    FULL_TURN_DEG,
    is_rotation,
    matrix_from_rpy_deg,
    rpy_deg_from_matrix,
    wrap_deg,
)

if TYPE_CHECKING:  # only for the annotation: the decoder does not need the config package at run time
    from hitchview.config.vehicle import VehicleConfig

# --- Parameter groups (PGN) -------------------------------------------------------------------------
PGN_VDS = 65256  # Vehicle Direction/Speed: compass bearing (SPN 165), pitch (SPN 583)
PGN_VDS2 = 64905  # Vehicle Direction/Speed 2: vehicle roll (SPN 3623)
PGN_SSI2 = 61481  # Slope Sensor Information 2: pitch / roll extended range
PGN_ARI = 61482  # Angular Rate Information: pitch / roll / yaw rate extended range

# --- Identifier layout --------------------------------------------------------------------------------
MAX_IDENTIFIER = (1 << 29) - 1
PDU2_MIN_PF = 240  # PF >= 240: PDU2 (broadcast), PS is the group extension and part of the PGN
MAX_PRIORITY = 7
DEFAULT_PRIORITY = 6  # VDS / VDS2 default priority (SAE J1939-71)
MAX_PGN = (1 << 18) - 1

# --- Scalings (SAE J1939-71 / J1939DA) ---------------------------------------------------------------
ANGLE_DEG_PER_BIT = 1.0 / 128.0  # SPN 165, 583, 3623
BEARING_OFFSET_DEG = 0.0
TILT_OFFSET_DEG = -200.0  # SPN 583 pitch, SPN 3623 roll
EXT_ANGLE_DEG_PER_BIT = 1.0 / 32768.0  # SSI2, 3 bytes
EXT_ANGLE_OFFSET_DEG = -250.0
RATE_DEG_S_PER_BIT = 1.0 / 128.0  # ARI, 2 bytes
RATE_OFFSET_DEG_S = -250.0

# Raw values at or above these are error / not-available indicators, never data.
NOT_AVAILABLE_MIN_2BYTE = 0xFB00
NOT_AVAILABLE_MIN_3BYTE = 0xFB0000
RAW_MAX_VALID_2BYTE = NOT_AVAILABLE_MIN_2BYTE - 1
NOT_AVAILABLE_2BYTE = 0xFFFF
J1939_DLC = 8

# A VDS (yaw, pitch) and a VDS2 (roll) from the same IMU form one sample when their stamps are at
# most this far apart: the CPAC IMU sends both per 20 Hz cycle (50 ms), a few ms apart.
PAIRING_WINDOW_NS = 25_000_000


FrameTuple = tuple[float, int, bytes]
"""A CAN frame as (timestamp in seconds, 29-bit arbitration id, data bytes)."""
Frame = can.Message | FrameTuple


class StampedMessage(can.Message):
    """A `can.Message` that also carries its exact receive time, `stamp_ns` (ns since the Unix epoch).

    python-can's `timestamp` is float seconds (~0.24 us resolution near 1.7e9 s); frames that arrive
    as `CanFrameBatch`es (integer ns) keep their stamp here so that it survives unchanged.
    `timestamp` is set from it too, for code that reads only python-can's field.
    """

    __slots__ = ("stamp_ns",)

    def __init__(self, *, stamp_ns: int, **kwargs: Any) -> None:
        """`stamp_ns` in ns since the epoch; every other argument is `can.Message`'s, by keyword."""
        super().__init__(**kwargs)
        self.stamp_ns = int(stamp_ns)


# ==== Identifiers ========================================================================================
@dataclass(frozen=True, slots=True)
class J1939Id:
    """Fields of a 29-bit J1939 identifier.

    `data_page` is the 2-bit (EDP, DP) pair; `pgn` includes PS only for PDU2 (PF >= 240), and for
    PDU1 groups `destination_address` is PS (None for PDU2).
    """

    priority: int
    data_page: int
    pdu_format: int
    pdu_specific: int
    source_address: int

    @property
    def pgn(self) -> int:
        ps = self.pdu_specific if self.pdu_format >= PDU2_MIN_PF else 0
        return (self.data_page << 16) | (self.pdu_format << 8) | ps

    @property
    def destination_address(self) -> int | None:
        return None if self.pdu_format >= PDU2_MIN_PF else self.pdu_specific


def parse_identifier(arbitration_id: int) -> J1939Id:
    """Split a 29-bit identifier into its J1939 fields. Raises DecodeError when it has more bits."""
    if not 0 <= arbitration_id <= MAX_IDENTIFIER:
        raise DecodeError(f"J1939 identifier {arbitration_id:#x}: expected 29 bits (0..{MAX_IDENTIFIER:#x})")
    return J1939Id(
        priority=(arbitration_id >> 26) & 0x7,
        data_page=(arbitration_id >> 24) & 0x3,
        pdu_format=(arbitration_id >> 16) & 0xFF,
        pdu_specific=(arbitration_id >> 8) & 0xFF,
        source_address=arbitration_id & 0xFF,
    )


def pgn_from_identifier(arbitration_id: int) -> int:
    """The PGN (18 bits) of a 29-bit identifier: PS included only when PF >= 240."""
    pf = (arbitration_id >> 16) & 0xFF
    if pf >= PDU2_MIN_PF:
        return (arbitration_id >> 8) & 0x3FFFF
    return (arbitration_id >> 8) & 0x3FF00


def source_address_from_identifier(arbitration_id: int) -> int:
    """The source address (low 8 bits) of a J1939 identifier."""
    return arbitration_id & 0xFF


def encode_identifier(
    pgn: int,
    source_address: int,
    priority: int = DEFAULT_PRIORITY,
    destination_address: int = J1939_GLOBAL_ADDRESS,
) -> int:
    """The 29-bit identifier of `pgn` sent by `source_address`.

    For PDU1 groups (PF < 240) the PGN's low byte must be 0 and PS carries `destination_address`;
    for PDU2 groups PS is the PGN's low byte and `destination_address` is not used.
    """
    if not 0 <= pgn <= MAX_PGN:
        raise ValueError(f"pgn {pgn}: expected 0..{MAX_PGN}")
    if not 0 <= priority <= MAX_PRIORITY:
        raise ValueError(f"priority {priority}: expected 0..{MAX_PRIORITY}")
    for name, value in (("source_address", source_address), ("destination_address", destination_address)):
        if not 0 <= value <= 0xFF:
            raise ValueError(f"{name} {value}: expected 0..255")
    pf = (pgn >> 8) & 0xFF
    if pf < PDU2_MIN_PF:
        if pgn & 0xFF:
            raise ValueError(f"pgn {pgn:#x}: a PDU1 group (PF {pf} < 240) has a zero low byte")
        pgn_bits = pgn | destination_address
    else:
        pgn_bits = pgn
    return (priority << 26) | (pgn_bits << 8) | source_address


# ==== Signal scalings =====================================================================================
@dataclass(frozen=True, slots=True)
class SignalLayout:
    """One little-endian unsigned signal: value = raw * scale + offset; raw >= not_available_min is N/A."""

    name: str  # the DBC signal name
    start_byte: int  # 0-based
    n_bytes: int
    scale: float
    offset: float

    @property
    def not_available_min(self) -> int:
        return NOT_AVAILABLE_MIN_2BYTE if self.n_bytes == 2 else NOT_AVAILABLE_MIN_3BYTE


# The angle and rate signals of imu.dbc (package data), by PGN (status / latency fields are not needed).
SIGNAL_LAYOUTS: dict[int, tuple[SignalLayout, ...]] = {
    PGN_VDS: (
        SignalLayout("CompassBearing", 0, 2, ANGLE_DEG_PER_BIT, BEARING_OFFSET_DEG),
        SignalLayout("Pitch", 4, 2, ANGLE_DEG_PER_BIT, TILT_OFFSET_DEG),
    ),
    PGN_VDS2: (SignalLayout("VehicleRoll", 0, 2, ANGLE_DEG_PER_BIT, TILT_OFFSET_DEG),),
    PGN_SSI2: (
        SignalLayout("PitchAngleExtendedRange", 0, 3, EXT_ANGLE_DEG_PER_BIT, EXT_ANGLE_OFFSET_DEG),
        SignalLayout("RollAngleExtendedRange", 3, 3, EXT_ANGLE_DEG_PER_BIT, EXT_ANGLE_OFFSET_DEG),
    ),
    PGN_ARI: (
        SignalLayout("PitchRateExtendedRange", 0, 2, RATE_DEG_S_PER_BIT, RATE_OFFSET_DEG_S),
        SignalLayout("RollRateExtendedRange", 2, 2, RATE_DEG_S_PER_BIT, RATE_OFFSET_DEG_S),
        SignalLayout("YawRateExtendedRange", 4, 2, RATE_DEG_S_PER_BIT, RATE_OFFSET_DEG_S),
    ),
}


def decode_signals(pgn: int, data: bytes) -> dict[str, float | None]:
    """Physical values (J1939 units and signs) of the angle/rate signals of `pgn`; None where N/A.

    Raises DecodeError for an unknown PGN or a frame too short to hold the signals.
    """
    layouts = SIGNAL_LAYOUTS.get(pgn)
    if layouts is None:
        raise DecodeError(f"PGN {pgn}: not one of the IMU groups {sorted(SIGNAL_LAYOUTS)}")
    out: dict[str, float | None] = {}
    for sig in layouts:
        end = sig.start_byte + sig.n_bytes
        if len(data) < end:
            raise DecodeError(f"PGN {pgn} signal {sig.name}: needs {end} bytes, frame has {len(data)}")
        raw = int.from_bytes(data[sig.start_byte : end], "little")
        out[sig.name] = None if raw >= sig.not_available_min else raw * sig.scale + sig.offset
    return out


def _raw_from_value(value: float, scale: float, offset: float, name: str) -> int:
    raw = round((value - offset) / scale)
    if not 0 <= raw <= RAW_MAX_VALID_2BYTE:
        raise ValueError(f"{name} {value}: outside the J1939 range of the signal")
    return raw


def encode_vds(bearing_deg: float, pitch_j1939_deg: float) -> bytes:
    """VDS data (8 bytes): bearing in [0, 360), J1939 pitch (nose up +); speed and altitude N/A."""
    bearing_raw = _raw_from_value(bearing_deg, ANGLE_DEG_PER_BIT, BEARING_OFFSET_DEG, "bearing_deg")
    pitch_raw = _raw_from_value(pitch_j1939_deg, ANGLE_DEG_PER_BIT, TILT_OFFSET_DEG, "pitch_j1939_deg")
    return (
        bearing_raw.to_bytes(2, "little")
        + NOT_AVAILABLE_2BYTE.to_bytes(2, "little")
        + pitch_raw.to_bytes(2, "little")
        + NOT_AVAILABLE_2BYTE.to_bytes(2, "little")
    )


def encode_vds2(roll_j1939_deg: float) -> bytes:
    """VDS2 data (8 bytes): J1939 roll (right side down +); the undefined bytes are 0xFF."""
    roll_raw = _raw_from_value(roll_j1939_deg, ANGLE_DEG_PER_BIT, TILT_OFFSET_DEG, "roll_j1939_deg")
    return roll_raw.to_bytes(2, "little") + b"\xff" * (J1939_DLC - 2)


# ==== Sign conventions ======================================================================
def flu_from_j1939(
    bearing_deg: float, pitch_j1939_deg: float, roll_j1939_deg: float
) -> tuple[float, float, float]:
    """(roll_deg, pitch_deg, yaw_deg) in FLU from J1939 bearing, pitch and roll (SAE J670)."""
    # "+ 0.0" turns -0.0 into 0.0 so a level sensor prints as 0.
    return roll_j1939_deg + 0.0, -pitch_j1939_deg + 0.0, wrap_deg(-bearing_deg) + 0.0


def j1939_from_flu(roll_deg: float, pitch_deg: float, yaw_deg: float) -> tuple[float, float, float]:
    """Inverse of `flu_from_j1939`: (bearing_deg in [0, 360), pitch_j1939_deg, roll_j1939_deg)."""
    bearing_deg = (-yaw_deg) % FULL_TURN_DEG
    return bearing_deg, -pitch_deg, roll_deg


# ==== IMUs and samples ======================================================================
@dataclass(frozen=True, eq=False)
class ImuMount:
    """Which body an IMU sits on and how: R_body_from_imu (3, 3) maps IMU axes into body FLU axes."""

    body: BodyName
    R_body_from_imu: NDArray[np.float64] = field(default_factory=lambda: np.eye(3))
    # Cached: the decoder skips the matrix round trip for identity mounts (most IMUs).
    is_identity: bool = field(init=False, repr=False, default=True)

    def __post_init__(self) -> None:
        if self.body not in BODIES:
            raise ConfigError(f"IMU mount body {self.body!r}: expected one of {BODIES}")
        R = np.array(self.R_body_from_imu, dtype=np.float64)
        if not is_rotation(R):
            raise ConfigError(f"IMU mount on {self.body}: R_body_from_imu is not a rotation matrix")
        R.setflags(write=False)
        object.__setattr__(self, "R_body_from_imu", R)
        object.__setattr__(self, "is_identity", bool(np.array_equal(R, np.eye(3))))

    @classmethod
    def from_rpy_deg(cls, body: BodyName, mounting_rpy_deg: ArrayLike = (0.0, 0.0, 0.0)) -> ImuMount:
        """Mount from the vehicle config's `mounting_rpy_deg` (IMU axes in the body, ZYX order)."""
        roll_deg, pitch_deg, yaw_deg = (float(v) for v in np.asarray(mounting_rpy_deg).reshape(3))
        return cls(body, matrix_from_rpy_deg(roll_deg, pitch_deg, yaw_deg))


def imu_mounts(vehicle: VehicleConfig) -> dict[int, ImuMount]:
    """{source address: ImuMount} of a vehicle file's `imus` (R_body_from_imu from `mounting_rpy_deg`).

    ConfigError when the file lists no IMU: a decoder without IMUs would silently ignore every frame.
    """
    if not vehicle.imus:
        raise ConfigError(
            f"vehicle {vehicle.name!r}: no imus configured (expected imus: [{{body, source_address}}])"
        )
    return {imu.source_address: ImuMount(imu.body, imu.R_body_from_imu) for imu in vehicle.imus}


@dataclass(frozen=True, slots=True)
class AngularRates:
    """ARI rates in J1939 axes (deg/s, about J670 x fwd, y right, z down); None where not available."""

    stamp_ns: int
    roll_rate_deg_s: float | None
    pitch_rate_deg_s: float | None
    yaw_rate_deg_s: float | None


@dataclass(frozen=True, slots=True)
class ExtendedTilt:
    """SSI2 pitch / roll extended range in J1939 signs (deg); None where not available."""

    stamp_ns: int
    pitch_j1939_deg: float | None
    roll_j1939_deg: float | None


@dataclass(slots=True)
class DecodeCounts:
    """Frame counters. Every frame lands in exactly one of decoded / ignored / rejected."""

    decoded: int = 0  # an IMU group from a configured IMU, with valid values
    ignored: int = 0  # another PGN, an unconfigured source address, 11-bit / remote / error frames
    rejected: int = 0  # short, not-available values, malformed identifier
    rejected_short: int = 0
    rejected_not_available: int = 0
    rejected_malformed: int = 0
    unpaired: int = 0  # decoded halves (VDS or VDS2) dropped because no partner came within the window

    def as_dict(self) -> dict[str, int]:
        return {name: getattr(self, name) for name in self.__slots__}


class _PendingPair:
    """The latest unpaired VDS and VDS2 halves of one IMU."""

    __slots__ = ("bearing_deg", "pitch_j1939_deg", "roll_j1939_deg", "vds2_stamp_ns", "vds_stamp_ns")

    def __init__(self) -> None:
        self.vds_stamp_ns: int | None = None
        self.bearing_deg = 0.0
        self.pitch_j1939_deg = 0.0
        self.vds2_stamp_ns: int | None = None
        self.roll_j1939_deg = 0.0


def stamp_ns_from_timestamp(timestamp_s: float) -> int:
    # python-can time stamps are float seconds: near 1.7e9 s a double resolves ~0.24 us, so frame stamps
    # are rounded to whole microseconds (what candump / asc logs hold) rather than to noise-level ns.
    """Frame time stamp (float seconds, as python-can gives it) to integer ns, on whole microseconds."""
    return round(timestamp_s * US_PER_S) * NS_PER_US


_stamp_ns = stamp_ns_from_timestamp  # the name the decoder has always used


def frame_stamp_ns(message: can.Message) -> int:
    """A frame's receive time in integer ns: exact for a `StampedMessage`, else from `timestamp`."""
    if isinstance(message, StampedMessage):
        return message.stamp_ns
    return stamp_ns_from_timestamp(message.timestamp)


def _raw16(data: bytes | bytearray, start: int) -> int:
    return data[start] | (data[start + 1] << 8)


def _raw24(data: bytes | bytearray, start: int) -> int:
    return data[start] | (data[start + 1] << 8) | (data[start + 2] << 16)


class ImuDecoder:
    """Decodes J1939 frames from the configured IMUs into `ImuSample`s (FLU, mounting applied).

    Pairing policy: VDS carries yaw + pitch, VDS2 carries roll. A sample is emitted when both halves of
    one IMU have arrived with stamps at most `pairing_window_ns` apart; its stamp is the later one.
    A newer half replaces an older unpaired one (counted in `counts.unpaired`). SSI2 / ARI frames are
    decoded into `latest_tilt` / `latest_rates` per source address and produce no sample.

    Never raises on a bad frame: it is counted in `counts` and dropped.
    """

    def __init__(self, imus: Mapping[int, ImuMount], pairing_window_ns: int = PAIRING_WINDOW_NS) -> None:
        for source_address in imus:
            if not 0 <= source_address <= J1939_MAX_SOURCE_ADDRESS:
                raise ConfigError(
                    f"IMU source address {source_address}: expected 0..{J1939_MAX_SOURCE_ADDRESS}"
                )
        self._imus = dict(imus)
        self._pairing_window_ns = pairing_window_ns
        self._pending = {sa: _PendingPair() for sa in self._imus}
        self.counts = DecodeCounts()
        self.latest_rates: dict[int, AngularRates] = {}
        self.latest_tilt: dict[int, ExtendedTilt] = {}

    @property
    def imus(self) -> Mapping[int, ImuMount]:
        return self._imus

    def feed(self, frame: Frame) -> ImuSample | None:
        """Consume one python-can Message or (timestamp_s, arbitration_id, data); maybe a sample."""
        if isinstance(frame, tuple):
            timestamp_s, arbitration_id, data = frame
            return self.feed_raw(timestamp_s, arbitration_id, data)
        if frame.is_error_frame or frame.is_remote_frame:
            self.counts.ignored += 1
            return None
        stamp_ns = frame.stamp_ns if isinstance(frame, StampedMessage) else None
        return self.feed_raw(
            frame.timestamp, frame.arbitration_id, frame.data, frame.is_extended_id, stamp_ns=stamp_ns
        )

    def samples(self, frames: Iterable[Frame]) -> Iterator[ImuSample]:
        """The samples of a frame stream, in order (the seam: an iterator of frames in, samples out)."""
        for frame in frames:
            sample = self.feed(frame)
            if sample is not None:
                yield sample

    def feed_raw(
        self,
        timestamp_s: float,
        arbitration_id: int,
        data: bytes | bytearray,
        is_extended_id: bool = True,
        stamp_ns: int | None = None,
    ) -> ImuSample | None:
        """Consume one frame given by its fields; returns a sample when this frame completes a pair.

        stamp_ns: the exact receive time (ns since the epoch) when known; else from `timestamp_s`.
        """
        counts = self.counts
        if not is_extended_id:
            counts.ignored += 1
            return None
        if not 0 <= arbitration_id <= MAX_IDENTIFIER:
            counts.rejected += 1
            counts.rejected_malformed += 1
            return None
        pending = self._pending.get(arbitration_id & 0xFF)
        pgn = pgn_from_identifier(arbitration_id)
        if pending is None or pgn not in SIGNAL_LAYOUTS:
            counts.ignored += 1
            return None
        source_address = arbitration_id & 0xFF
        if stamp_ns is None:
            stamp_ns = _stamp_ns(timestamp_s)
        n = len(data)
        if pgn == PGN_VDS:
            if n < 6:
                self._reject_short()
                return None
            bearing_raw = _raw16(data, 0)
            pitch_raw = _raw16(data, 4)
            if bearing_raw >= NOT_AVAILABLE_MIN_2BYTE or pitch_raw >= NOT_AVAILABLE_MIN_2BYTE:
                self._reject_not_available()
                return None
            counts.decoded += 1
            if pending.vds_stamp_ns is not None:
                counts.unpaired += 1
            pending.vds_stamp_ns = stamp_ns
            pending.bearing_deg = bearing_raw * ANGLE_DEG_PER_BIT + BEARING_OFFSET_DEG
            pending.pitch_j1939_deg = pitch_raw * ANGLE_DEG_PER_BIT + TILT_OFFSET_DEG
            return self._try_pair(source_address, pending)
        if pgn == PGN_VDS2:
            if n < 2:
                self._reject_short()
                return None
            roll_raw = _raw16(data, 0)
            if roll_raw >= NOT_AVAILABLE_MIN_2BYTE:
                self._reject_not_available()
                return None
            counts.decoded += 1
            if pending.vds2_stamp_ns is not None:
                counts.unpaired += 1
            pending.vds2_stamp_ns = stamp_ns
            pending.roll_j1939_deg = roll_raw * ANGLE_DEG_PER_BIT + TILT_OFFSET_DEG
            return self._try_pair(source_address, pending)
        if pgn == PGN_SSI2:
            if n < 6:
                self._reject_short()
                return None
            pitch_raw, roll_raw = _raw24(data, 0), _raw24(data, 3)
            if pitch_raw >= NOT_AVAILABLE_MIN_3BYTE and roll_raw >= NOT_AVAILABLE_MIN_3BYTE:
                self._reject_not_available()
                return None
            counts.decoded += 1
            self.latest_tilt[source_address] = ExtendedTilt(
                stamp_ns,
                None
                if pitch_raw >= NOT_AVAILABLE_MIN_3BYTE
                else pitch_raw * EXT_ANGLE_DEG_PER_BIT + EXT_ANGLE_OFFSET_DEG,
                None
                if roll_raw >= NOT_AVAILABLE_MIN_3BYTE
                else roll_raw * EXT_ANGLE_DEG_PER_BIT + EXT_ANGLE_OFFSET_DEG,
            )
            return None
        # PGN_ARI: bytes 1-2 pitch rate (J670 y), 3-4 roll rate (x), 5-6 yaw rate (z).
        if n < 6:
            self._reject_short()
            return None
        raws = (_raw16(data, 0), _raw16(data, 2), _raw16(data, 4))
        if all(raw >= NOT_AVAILABLE_MIN_2BYTE for raw in raws):
            self._reject_not_available()
            return None
        counts.decoded += 1
        pitch_rate, roll_rate, yaw_rate = (
            None if raw >= NOT_AVAILABLE_MIN_2BYTE else raw * RATE_DEG_S_PER_BIT + RATE_OFFSET_DEG_S
            for raw in raws
        )
        self.latest_rates[source_address] = AngularRates(stamp_ns, roll_rate, pitch_rate, yaw_rate)
        return None

    def _reject_short(self) -> None:
        self.counts.rejected += 1
        self.counts.rejected_short += 1

    def _reject_not_available(self) -> None:
        self.counts.rejected += 1
        self.counts.rejected_not_available += 1

    def _try_pair(self, source_address: int, pending: _PendingPair) -> ImuSample | None:
        vds_stamp_ns, vds2_stamp_ns = pending.vds_stamp_ns, pending.vds2_stamp_ns
        if vds_stamp_ns is None or vds2_stamp_ns is None:
            return None
        if abs(vds_stamp_ns - vds2_stamp_ns) > self._pairing_window_ns:
            # Too far apart: keep only the newer half, the older one can no longer pair.
            self.counts.unpaired += 1
            if vds_stamp_ns < vds2_stamp_ns:
                pending.vds_stamp_ns = None
            else:
                pending.vds2_stamp_ns = None
            return None
        pending.vds_stamp_ns = pending.vds2_stamp_ns = None
        roll_deg, pitch_deg, yaw_deg = flu_from_j1939(
            pending.bearing_deg, pending.pitch_j1939_deg, pending.roll_j1939_deg
        )
        mount = self._imus[source_address]
        if not mount.is_identity:
            R_world_from_imu = matrix_from_rpy_deg(roll_deg, pitch_deg, yaw_deg)
            roll_deg, pitch_deg, yaw_deg = rpy_deg_from_matrix(R_world_from_imu @ mount.R_body_from_imu.T)
        return ImuSample(
            stamp_ns=max(vds_stamp_ns, vds2_stamp_ns),
            frame_id=mount.body,
            source_address=source_address,
            roll_deg=roll_deg,
            pitch_deg=pitch_deg,
            yaw_deg=yaw_deg,
        )
