"""J1939 identifiers, the fast signal decoder against cantools, sign conventions and the IMU decoder."""

from __future__ import annotations

import random

import can
import cantools.j1939
import numpy as np
import pytest

from hitchview.can.dbc import DbcDecoder, load_imu_database
from hitchview.can.j1939 import (
    ANGLE_DEG_PER_BIT,
    NOT_AVAILABLE_MIN_2BYTE,
    NOT_AVAILABLE_MIN_3BYTE,
    PAIRING_WINDOW_NS,
    PGN_ARI,
    PGN_SSI2,
    PGN_VDS,
    PGN_VDS2,
    SIGNAL_LAYOUTS,
    ImuDecoder,
    ImuMount,
    decode_signals,
    encode_identifier,
    encode_vds,
    encode_vds2,
    flu_from_j1939,
    j1939_from_flu,
    parse_identifier,
    pgn_from_identifier,
    source_address_from_identifier,
)
from hitchview.errors import ConfigError, DecodeError
from hitchview.geometry.rotations import matrix_from_rpy_deg, rpy_deg_from_matrix, wrap_deg

TRACTOR_SA = 0x80
TRAILER_SA = 0x81
T0_S = 1_700_000_000.0


@pytest.fixture(scope="module")
def dbc() -> DbcDecoder:
    return DbcDecoder(load_imu_database())


def test_identifier_pdu2_round_trip() -> None:
    arbitration_id = encode_identifier(PGN_VDS, TRACTOR_SA, priority=6)
    assert arbitration_id == 0x18FEE880
    fields = parse_identifier(arbitration_id)
    assert (fields.priority, fields.data_page, fields.pdu_format, fields.pdu_specific) == (6, 0, 0xFE, 0xE8)
    assert fields.pgn == PGN_VDS and fields.destination_address is None
    assert pgn_from_identifier(arbitration_id) == PGN_VDS
    assert source_address_from_identifier(arbitration_id) == TRACTOR_SA
    assert cantools.j1939.pgn_from_frame_id(arbitration_id) == PGN_VDS


def test_identifier_pdu1_destination_not_in_pgn() -> None:
    # PF 0xEA < 240 (Request, PGN 59904): PS is a destination address, not part of the PGN.
    pgn_request = 0xEA00
    arbitration_id = encode_identifier(pgn_request, 0x80, priority=6, destination_address=0x81)
    assert arbitration_id == 0x18EA8180
    fields = parse_identifier(arbitration_id)
    assert fields.pgn == pgn_request and fields.destination_address == 0x81
    assert pgn_from_identifier(arbitration_id) == pgn_request
    assert cantools.j1939.pgn_from_frame_id(arbitration_id) == pgn_request
    with pytest.raises(ValueError):
        encode_identifier(0xEA81, 0x80)  # PDU1 PGN with a non-zero low byte


def test_identifier_random_round_trip_matches_cantools() -> None:
    rng = random.Random(7)
    for _ in range(500):
        arbitration_id = rng.getrandbits(29)
        fields = parse_identifier(arbitration_id)
        ref = cantools.j1939.frame_id_unpack(arbitration_id)
        assert fields.pgn == cantools.j1939.pgn_from_frame_id(arbitration_id)
        assert fields.source_address == ref.source_address and fields.priority == ref.priority
        rebuilt = encode_identifier(
            fields.pgn,
            fields.source_address,
            fields.priority,
            destination_address=fields.destination_address or 0,
        )
        assert rebuilt == arbitration_id
    with pytest.raises(DecodeError):
        parse_identifier(1 << 29)


def _random_payload(rng: random.Random) -> bytes:
    return bytes(rng.getrandbits(8) for _ in range(8))


@pytest.mark.parametrize("pgn", [PGN_VDS, PGN_VDS2, PGN_SSI2, PGN_ARI])
def test_fast_decoder_agrees_with_cantools(dbc: DbcDecoder, pgn: int) -> None:
    rng = random.Random(pgn)
    arbitration_id = encode_identifier(pgn, rng.randrange(0, 0xFE), priority=rng.randrange(8))
    checked = 0
    for _ in range(2000):
        data = _random_payload(rng)
        fast = decode_signals(pgn, data)
        ref = dbc.decode(arbitration_id, data)
        raw = dbc.decode(arbitration_id, data, scaling=False)
        for name, value in fast.items():
            if value is None:
                n_bytes = next(s.n_bytes for s in SIGNAL_LAYOUTS[pgn] if s.name == name)
                limit = NOT_AVAILABLE_MIN_2BYTE if n_bytes == 2 else NOT_AVAILABLE_MIN_3BYTE
                assert raw[name] >= limit
            else:
                assert value == pytest.approx(ref[name], abs=1e-9)
                checked += 1
    assert checked > 1000


def test_dbc_matches_by_pgn_whatever_the_source_address(dbc: DbcDecoder) -> None:
    data = encode_vds(90.0, 1.5)
    for source_address in (0x00, 0x80, 0xFD):
        values = dbc.decode(encode_identifier(PGN_VDS, source_address), data)
        assert values["CompassBearing"] == pytest.approx(90.0)
        assert values["Pitch"] == pytest.approx(1.5)
    assert dbc.pgns == tuple(sorted((PGN_VDS, PGN_VDS2, PGN_SSI2, PGN_ARI)))


def test_sign_conversion_into_flu() -> None:
    # Bearing 30 deg clockwise from north = yaw -30 in FLU (z up); nose up 2 = FLU pitch -2.
    assert flu_from_j1939(30.0, 2.0, 3.0) == (3.0, -2.0, -30.0)
    assert flu_from_j1939(350.0, 0.0, 0.0)[2] == pytest.approx(10.0)
    assert flu_from_j1939(180.0, 0.0, 0.0)[2] == 180.0  # wrapped into (-180, 180]
    assert wrap_deg(-180.0) == 180.0 and wrap_deg(540.0) == 180.0 and wrap_deg(-190.0) == 170.0
    for yaw in (-179.5, -30.0, 0.0, 45.0, 180.0):
        bearing, pitch_j, roll_j = j1939_from_flu(1.0, -2.0, yaw)
        assert 0.0 <= bearing < 360.0
        assert flu_from_j1939(bearing, pitch_j, roll_j) == pytest.approx((1.0, -2.0, yaw))


def _frames(stamp_s: float, sa: int, roll: float, pitch: float, yaw: float) -> list[tuple[float, int, bytes]]:
    bearing, pitch_j, roll_j = j1939_from_flu(roll, pitch, yaw)
    return [
        (stamp_s, encode_identifier(PGN_VDS, sa), encode_vds(bearing, pitch_j)),
        (stamp_s + 0.002, encode_identifier(PGN_VDS2, sa), encode_vds2(roll_j)),
    ]


def test_decoder_pairs_vds_and_vds2() -> None:
    decoder = ImuDecoder({TRACTOR_SA: ImuMount("tractor"), TRAILER_SA: ImuMount("trailer")})
    frames = _frames(T0_S, TRACTOR_SA, 1.25, -2.5, 33.3) + _frames(
        T0_S + 0.01, TRAILER_SA, -0.5, 0.75, -150.0
    )
    samples = list(decoder.samples(frames))
    assert [s.frame_id for s in samples] == ["tractor", "trailer"]
    tractor, trailer = samples
    assert tractor.stamp_ns == 1_700_000_000_002_000_000  # whole microseconds
    assert tractor.source_address == TRACTOR_SA
    half_bit = ANGLE_DEG_PER_BIT / 2
    assert tractor.roll_deg == pytest.approx(1.25, abs=half_bit)
    assert tractor.pitch_deg == pytest.approx(-2.5, abs=half_bit)
    assert tractor.yaw_deg == pytest.approx(33.3, abs=half_bit)
    assert trailer.yaw_deg == pytest.approx(-150.0, abs=half_bit)
    assert decoder.counts.decoded == 4 and decoder.counts.rejected == 0 and decoder.counts.ignored == 0


def test_decoder_pairing_window() -> None:
    decoder = ImuDecoder({TRACTOR_SA: ImuMount("tractor")})
    vds, vds2 = _frames(T0_S, TRACTOR_SA, 0.0, 0.0, 0.0)
    late_vds2 = (T0_S + 2 * PAIRING_WINDOW_NS / 1e9, vds2[1], vds2[2])
    assert decoder.feed(vds) is None
    assert decoder.feed(late_vds2) is None  # too far apart: the VDS is dropped
    assert decoder.counts.unpaired == 1
    fresh_vds = (late_vds2[0] + 0.001, vds[1], vds[2])
    assert decoder.feed(fresh_vds) is not None


def test_not_available_and_short_frames_are_rejected_never_decoded() -> None:
    decoder = ImuDecoder({TRACTOR_SA: ImuMount("tractor")})
    vds_id = encode_identifier(PGN_VDS, TRACTOR_SA)
    vds2_id = encode_identifier(PGN_VDS2, TRACTOR_SA)
    good_vds2 = encode_vds2(0.0)
    bad = [
        (T0_S, vds_id, b"\x00\xfb" + encode_vds(0.0, 0.0)[2:]),  # bearing 0xFB00: error
        (T0_S, vds_id, encode_vds(0.0, 0.0)[:4] + b"\xff\xff\xff\xff"),  # pitch not available
        (T0_S, vds2_id, b"\xff\xfe" + good_vds2[2:]),  # roll 0xFEFF
        (T0_S, vds_id, b"\x00\x10\xff"),  # short
        (T0_S, vds2_id, b"\x00"),  # short
        (T0_S, encode_identifier(PGN_SSI2, TRACTOR_SA), b"\x00\x00\xfb\xff\xff\xff\xff\xff"),  # both N/A
    ]
    for frame in bad:
        assert decoder.feed(frame) is None
    # A valid VDS2 now must not pair with any of the rejected VDS frames.
    assert decoder.feed((T0_S, vds2_id, good_vds2)) is None
    counts = decoder.counts
    assert counts.rejected == 6 and counts.rejected_not_available == 4 and counts.rejected_short == 2
    assert counts.decoded == 1
    assert decoder.feed((T0_S + 0.001, 1 << 30, b"\x00" * 8)) is None  # > 29 bits
    assert counts.rejected_malformed == 1


def test_ignored_frames() -> None:
    decoder = ImuDecoder({TRACTOR_SA: ImuMount("tractor")})
    vds = encode_vds(10.0, 0.0)
    frames = [
        can.Message(timestamp=T0_S, arbitration_id=encode_identifier(PGN_VDS, 0x99), data=vds),  # other SA
        can.Message(timestamp=T0_S, arbitration_id=0x0CF00400, data=bytes(8)),  # EEC1, other PGN
        can.Message(timestamp=T0_S, arbitration_id=0x123, is_extended_id=False, data=bytes(8)),
        can.Message(timestamp=T0_S, is_error_frame=True),
    ]
    assert list(decoder.samples(frames)) == []
    assert decoder.counts.ignored == 4 and decoder.counts.decoded == 0


def test_ssi2_and_ari_are_decoded_into_latest_values() -> None:
    decoder = ImuDecoder({TRACTOR_SA: ImuMount("tractor")})
    pitch_raw = round((1.5 + 250.0) * 32768)
    roll_raw = round((-3.0 + 250.0) * 32768)
    ssi2 = pitch_raw.to_bytes(3, "little") + roll_raw.to_bytes(3, "little") + b"\x00\x14"
    rates = [round((r + 250.0) * 128) for r in (1.0, -2.0, 10.0)]  # pitch, roll, yaw rate
    ari = b"".join(r.to_bytes(2, "little") for r in rates) + b"\xc0\x0a"
    decoder.feed((T0_S, encode_identifier(PGN_SSI2, TRACTOR_SA, priority=3), ssi2))
    decoder.feed((T0_S, encode_identifier(PGN_ARI, TRACTOR_SA, priority=3), ari))
    tilt = decoder.latest_tilt[TRACTOR_SA]
    assert tilt.pitch_j1939_deg == pytest.approx(1.5) and tilt.roll_j1939_deg == pytest.approx(-3.0)
    rate = decoder.latest_rates[TRACTOR_SA]
    assert (rate.pitch_rate_deg_s, rate.roll_rate_deg_s, rate.yaw_rate_deg_s) == (1.0, -2.0, 10.0)
    assert decoder.counts.decoded == 2


def test_mounting_rotation_is_applied() -> None:
    # IMU mounted turned 90 deg to the left (yaw) and rolled 5 deg in the body.
    R_body_from_imu = matrix_from_rpy_deg(5.0, 0.0, 90.0)
    R_world_from_body_true = matrix_from_rpy_deg(2.0, -3.0, 40.0)
    R_world_from_imu = R_world_from_body_true @ R_body_from_imu
    roll_imu, pitch_imu, yaw_imu = rpy_deg_from_matrix(R_world_from_imu)
    decoder = ImuDecoder({TRAILER_SA: ImuMount("trailer", R_body_from_imu)})
    (sample,) = decoder.samples(_frames(T0_S, TRAILER_SA, roll_imu, pitch_imu, yaw_imu))
    assert sample.frame_id == "trailer"
    # Within the quantisation of the sensor angles (1/128 deg each).
    np.testing.assert_allclose(sample.R_world_from_body, R_world_from_body_true, atol=3e-4)
    assert (sample.roll_deg, sample.pitch_deg, sample.yaw_deg) == pytest.approx((2.0, -3.0, 40.0), abs=0.02)
    # From the config's mounting_rpy_deg too.
    assert np.allclose(ImuMount.from_rpy_deg("trailer", (5.0, 0.0, 90.0)).R_body_from_imu, R_body_from_imu)


def test_mount_validation() -> None:
    with pytest.raises(ConfigError):
        ImuMount("dolly")  # type: ignore[arg-type]
    with pytest.raises(ConfigError):
        ImuMount("tractor", np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ConfigError):
        ImuDecoder({0xFF: ImuMount("tractor")})
