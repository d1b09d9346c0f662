"""FusionOutput <-> FusedOrientation (units as the schema says) and the poses the BEV gets from it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hitchview.adapters.fusion import (
    RAD2_PER_DEG2,
    fused_orientation,
    fusion_output,
    poses_from_fused_orientation,
    poses_from_fusion_output,
)
from hitchview.core.poses import BodyPoses
from hitchview.core.samples import ImuSample
from hitchview.errors import DecodeError
from hitchview.fusion.filter import ArticulationFilter, FusionOutput
from hitchview.msgs import FusedOrientation, decode, encode
from hitchview.testing import load_shipped

T0_NS = 1_700_000_000_000_000_000
STEP_NS = 50_000_000


def _filter_output() -> FusionOutput:
    """A real filter output: the tractor tilted, the trailer articulated by 25 degrees."""
    flt = ArticulationFilter()
    out = None
    for k in range(20):
        stamp_ns = T0_NS + k * STEP_NS
        flt.process_imu(ImuSample(stamp_ns, "tractor", 0x80, 2.0, -3.0, 10.0))
        out = flt.process_imu(ImuSample(stamp_ns + 1_000_000, "trailer", 0x81, -1.0, 1.5, 35.0))
    assert out is not None
    return out


def test_output_round_trips_through_the_message_bytes() -> None:
    output = _filter_output()
    msg = decode(FusedOrientation, encode(fused_orientation(output, last_visual_stamp_ns=T0_NS)))
    assert msg.last_visual_stamp_ns == T0_NS
    back = fusion_output(msg)
    assert back.stamp_ns == output.stamp_ns and back.status == output.status
    for name in ("roll_rel_deg", "pitch_rel_deg", "yaw_rel_deg", "yaw_rate_deg_s", "yaw_bias_deg"):
        assert getattr(back, name) == pytest.approx(getattr(output, name), abs=1e-9), name
    for name in ("R_tractor_from_trailer", "R_bev_from_tractor", "R_bev_from_trailer"):
        np.testing.assert_allclose(getattr(back, name), getattr(output, name), atol=1e-12)
    np.testing.assert_allclose(back.covariance, output.covariance, rtol=1e-12)


def test_covariance_travels_in_radians() -> None:
    output = _filter_output()
    msg = fused_orientation(output)
    yaw_variance_rad2 = msg.covariance[2 * 7 + 2]
    assert yaw_variance_rad2 == pytest.approx(output.covariance[2, 2] * math.radians(1.0) ** 2)
    assert pytest.approx((math.pi / 180.0) ** 2) == RAD2_PER_DEG2


@pytest.mark.parametrize("status", ["ok", "degraded", "stale", "initialising"])
def test_every_status_round_trips(status: str) -> None:
    output = _filter_output()
    changed = FusionOutput(**{**output.__dict__, "status": status})
    assert fusion_output(fused_orientation(changed)).status == status


def test_a_covariance_of_the_wrong_size_is_a_decode_error() -> None:
    msg = fused_orientation(_filter_output())
    del msg.covariance[-1]
    with pytest.raises(DecodeError, match="covariance"):
        fusion_output(msg)


def test_poses_from_the_message_equal_those_from_the_imus() -> None:
    vehicle = load_shipped("sim")
    output = _filter_output()
    direct = poses_from_fusion_output(vehicle, output)
    received = poses_from_fused_orientation(
        vehicle, decode(FusedOrientation, encode(fused_orientation(output)))
    )
    np.testing.assert_allclose(received.T_bev_from_trailer, direct.T_bev_from_trailer, atol=1e-12)
    # The same poses as from the IMUs' world angles (a straight start: the first relative yaw is the bias).
    from_imus = BodyPoses.from_imu_rpy_deg(vehicle, (2.0, -3.0, 10.0), (-1.0, 1.5, 35.0))
    np.testing.assert_allclose(direct.T_bev_from_tractor, from_imus.T_bev_from_tractor, atol=1e-6)
