"""Vehicle motion: scripted manoeuvres, articulated kinematics about the hitch, bodies on the terrain.

A manoeuvre gives the tractor's planar motion over time (speed along its heading, and either its
yaw rate or a target articulation that a steering controller tracks); the trailer follows the
no-slip kinematics of a body pulled (or pushed) at the hitch. `articulate` instead swings both
bodies about a fixed hitch, as an articulated wheel loader steers standing still.
`figure8_articulate` alternates the two: two loops of the figure-8, then one articulation sweep
standing still (within +-ARTICULATE_LIMIT_DEG), and again, for long drives.

Planar state (world frame, z up): tractor origin (x, y), tractor heading psi and the planar
articulation gamma = psi_trailer - psi_tractor (positive: trailer turned left / ccw relative to the
tractor, the sign of the articulation yaw in the conventions).

On the terrain (`pose_on_terrain`): each body's roll and pitch come from a plane fitted to terrain
heights sampled over its footprint; the tractor's origin sits on its fitted plane; the trailer hangs
on the hitch (its plane is fitted through the hitch point, so T_world_from_trailer =
T_world_from_tractor @ T_tractor_from_hitch @ R(articulation) @ T_hitch_from_trailer holds exactly,
as the BEV renderer's pose model assumes).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hitchview.config.vehicle import FootprintConfig, VehicleConfig
from hitchview.geometry.rotations import matrix_from_rpy, rpy_deg_from_matrix
from hitchview.geometry.transforms import make_transform
from hitchview.sim.worlds import Site, World

FloatArray = NDArray[np.float64]

MANOEUVRES: tuple[str, ...] = (
    "still",
    "straight",
    "articulate",
    "figure8",
    "reverse_park",
    "figure8_articulate",
)

# Kinematics integration step (s); poses between steps are interpolated linearly.
INTEGRATION_DT_S = 0.01
# Footprint samples per axis for the terrain plane fit.
FOOTPRINT_SAMPLES = 5
# Manoeuvre parameters (m/s, m, deg, s).
DRIVE_SPEED_M_S = 1.5
SPEED_RAMP_S = 1.0
FIGURE8_RADIUS_M = 7.0
ARTICULATE_LIMIT_DEG = 35.0
ARTICULATE_PERIOD_S = 12.0
# figure8_articulate: this many loops of the 8 between articulation sweeps (the 8 closes).
FIGURE8_LOOPS_PER_SEGMENT = 2
REVERSE_SPEED_M_S = -1.0
REVERSE_STRAIGHT_S = 3.0
REVERSE_TARGET_DEG = 25.0
REVERSE_TURN_RAMP_S = 4.0
# Articulation controller gain (1/s) and the tractor's largest yaw rate (rad/s).
ARTICULATION_GAIN_PER_S = 1.5
MAX_YAW_RATE_RAD_S = 0.6


@dataclass(frozen=True)
class PlanarState:
    """Tractor origin (world x, y, m), heading (rad) and planar articulation (rad) at t_s."""

    t_s: float
    x_m: float
    y_m: float
    heading_rad: float
    articulation_rad: float


@dataclass(frozen=True)
class Trajectory:
    """Sampled planar states (arrays of equal length, uniform INTEGRATION_DT_S steps from t = 0)."""

    t_s: FloatArray
    x_m: FloatArray
    y_m: FloatArray
    heading_rad: FloatArray
    articulation_rad: FloatArray

    def at(self, t_s: float) -> PlanarState:
        """Linear interpolation (clamped to the sampled interval)."""
        t = min(max(t_s, float(self.t_s[0])), float(self.t_s[-1]))
        return PlanarState(
            t_s,
            float(np.interp(t, self.t_s, self.x_m)),
            float(np.interp(t, self.t_s, self.y_m)),
            float(np.interp(t, self.t_s, self.heading_rad)),
            float(np.interp(t, self.t_s, self.articulation_rad)),
        )


@dataclass(frozen=True)
class VehiclePose:
    """Both bodies' true poses in the world (4x4), as the motion put them on the terrain."""

    T_world_from_tractor: FloatArray
    T_world_from_trailer: FloatArray

    @property
    def R_tractor_from_trailer(self) -> FloatArray:
        return self.T_world_from_tractor[:3, :3].T @ self.T_world_from_trailer[:3, :3]

    @property
    def tractor_rpy_deg(self) -> tuple[float, float, float]:
        return rpy_deg_from_matrix(self.T_world_from_tractor[:3, :3])

    @property
    def trailer_rpy_deg(self) -> tuple[float, float, float]:
        return rpy_deg_from_matrix(self.T_world_from_trailer[:3, :3])

    @property
    def T_world_from_bev(self) -> FloatArray:
        """The bev frame: at the tractor origin, z up, x along the tractor's level heading."""
        yaw_rad = math.radians(self.tractor_rpy_deg[2])
        return make_transform(matrix_from_rpy(0.0, 0.0, yaw_rad), self.T_world_from_tractor[:3, 3])

    def T_bev_from(self, body: str) -> FloatArray:
        T_world = self.T_world_from_tractor if body == "tractor" else self.T_world_from_trailer
        return np.linalg.inv(self.T_world_from_bev) @ T_world


def _rpy_from_normal(normal: FloatArray, heading_rad: float) -> tuple[float, float]:
    """Roll and pitch (rad) of a body heading `heading_rad` whose z axis is `normal` (world, up).

    R = Rz(psi) Ry(p) Rx(r) has z axis Rz(psi) (cos r sin p, -sin r, cos r cos p).
    """
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    nx = c * normal[0] + s * normal[1]
    ny = -s * normal[0] + c * normal[1]
    roll = -math.asin(max(-1.0, min(1.0, ny)))
    pitch = math.atan2(nx, normal[2])
    return roll, pitch


def _footprint_xy(fp: FootprintConfig, origin_xy: FloatArray, heading_rad: float) -> FloatArray:
    """(n, 2) world xy of a grid of points over a body footprint placed at origin / heading."""
    u = np.linspace(fp.x_min_m, fp.x_max_m, FOOTPRINT_SAMPLES)
    v = np.linspace(fp.y_min_m, fp.y_max_m, FOOTPRINT_SAMPLES)
    lx, ly = (a.ravel() for a in np.meshgrid(u, v))
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    # numpy's stubs type np.c_[...] as Any
    xy: FloatArray = np.c_[origin_xy[0] + c * lx - s * ly, origin_xy[1] + s * lx + c * ly]
    return xy


def _normal_of(slope_xy: FloatArray) -> FloatArray:
    n = np.array([-slope_xy[0], -slope_xy[1], 1.0])
    unit: FloatArray = n / np.linalg.norm(n)  # numpy types this division Any
    return unit


def pose_on_terrain(world: World, vehicle: VehicleConfig, state: PlanarState) -> VehiclePose:
    """Both bodies on the terrain for a planar state (module docstring: how)."""
    psi, gamma = state.heading_rad, state.articulation_rad
    origin_xy = np.array([state.x_m, state.y_m])
    # Tractor: least-squares plane z = a + b dx + c dy over its footprint.
    pts = _footprint_xy(vehicle.bodies.tractor.footprint, origin_xy, psi)
    z = world.height_m(pts[:, 0], pts[:, 1])
    A = np.c_[np.ones(len(pts)), pts - origin_xy]
    (a, b, c), *_ = np.linalg.lstsq(A, z, rcond=None)
    roll, pitch = _rpy_from_normal(_normal_of(np.array([b, c])), psi)
    T_world_from_tractor = make_transform(matrix_from_rpy(roll, pitch, psi), [state.x_m, state.y_m, a])
    hitch = T_world_from_tractor @ np.r_[vehicle.hitch.position_in_tractor_m, 1.0]
    # Trailer: plane through the hitch point, slopes by least squares over its footprint.
    psi_t = psi + gamma
    offset = np.asarray(vehicle.hitch.trailer_origin_in_hitch_m)
    trailer_xy = hitch[:2] + offset[0] * np.array([math.cos(psi_t), math.sin(psi_t)])
    pts = _footprint_xy(vehicle.bodies.trailer.footprint, trailer_xy, psi_t)
    z = world.height_m(pts[:, 0], pts[:, 1]) - hitch[2]
    slopes, *_ = np.linalg.lstsq(pts - hitch[:2], z, rcond=None)
    roll_t, pitch_t = _rpy_from_normal(_normal_of(slopes), psi_t)
    R_world_from_trailer = matrix_from_rpy(roll_t, pitch_t, psi_t)
    T_world_from_trailer = make_transform(R_world_from_trailer, hitch[:3] + R_world_from_trailer @ offset)
    return VehiclePose(T_world_from_tractor, T_world_from_trailer)


# --- manoeuvres ----------------------------------------------------------------------------------

SpeedFn = Callable[[float], float]


@dataclass(frozen=True)
class _Script:
    """speed(t) m/s; yaw_rate(t) rad/s or target_articulation(t) rad (steering by articulation)."""

    speed: SpeedFn
    yaw_rate: SpeedFn | None = None
    target_articulation: SpeedFn | None = None


def _ramp(t: float, duration: float) -> float:
    u = min(max(t / duration, 0.0), 1.0)
    return u * u * (3.0 - 2.0 * u)


def _script(name: str) -> _Script:
    if name == "still":
        return _Script(lambda t: 0.0, yaw_rate=lambda t: 0.0)
    if name == "straight":
        return _Script(lambda t: DRIVE_SPEED_M_S * _ramp(t, SPEED_RAMP_S), yaw_rate=lambda t: 0.0)
    if name == "figure8":
        loop_s = 2.0 * math.pi * FIGURE8_RADIUS_M / DRIVE_SPEED_M_S

        def yaw_rate(t: float) -> float:
            # One full left circle, then one right circle; smooth (0.5 s) changes of direction.
            sign = math.tanh(4.0 * math.sin(math.pi * t / loop_s))
            return sign * DRIVE_SPEED_M_S * _ramp(t, SPEED_RAMP_S) / FIGURE8_RADIUS_M

        return _Script(lambda t: DRIVE_SPEED_M_S * _ramp(t, SPEED_RAMP_S), yaw_rate=yaw_rate)
    if name == "reverse_park":
        limit = math.radians(REVERSE_TARGET_DEG)
        return _Script(
            lambda t: REVERSE_SPEED_M_S * _ramp(t, SPEED_RAMP_S),
            target_articulation=lambda t: limit * _ramp(t - REVERSE_STRAIGHT_S, REVERSE_TURN_RAMP_S),
        )
    raise ValueError(f"manoeuvre {name!r}: expected one of {', '.join(MANOEUVRES)}")


def start_state(vehicle: VehicleConfig, site: Site) -> PlanarState:
    """The tractor placed so that its hitch is on the site's hitch point."""
    psi = math.radians(site.tractor_heading_deg)
    back = -vehicle.hitch.position_in_tractor_m[0]
    return PlanarState(
        0.0,
        site.hitch_xy[0] + back * math.cos(psi),
        site.hitch_xy[1] + back * math.sin(psi),
        psi,
        math.radians(site.articulation_deg),
    )


def _alternating(vehicle: VehicleConfig, start: PlanarState, duration_s: float) -> Trajectory:
    """figure8_articulate: segments of two figure-8 loops and one articulation sweep, joined."""
    loop_s = 2.0 * math.pi * FIGURE8_RADIUS_M / DRIVE_SPEED_M_S
    segments = [("figure8", FIGURE8_LOOPS_PER_SEGMENT * loop_s), ("articulate", ARTICULATE_PERIOD_S)]
    parts: list[Trajectory] = []
    t0, state, k = 0.0, start, 0
    while t0 < duration_s:
        name, length_s = segments[k % len(segments)]
        part = trajectory(vehicle, name, state, min(length_s, duration_s - t0) + INTEGRATION_DT_S)
        n = len(part.t_s) - 1  # the last sample is the next segment's first
        parts.append(
            Trajectory(
                part.t_s[:n] + t0, part.x_m[:n], part.y_m[:n], part.heading_rad[:n], part.articulation_rad[:n]
            )
        )
        t0 += float(part.t_s[n])
        state = PlanarState(
            t0,
            float(part.x_m[n]),
            float(part.y_m[n]),
            float(part.heading_rad[n]),
            float(part.articulation_rad[n]),
        )
        k += 1
    return Trajectory(
        *(
            np.concatenate([getattr(p, name) for p in parts] + [np.array([getattr(state, attr)])])
            for name, attr in (
                ("t_s", "t_s"),
                ("x_m", "x_m"),
                ("y_m", "y_m"),
                ("heading_rad", "heading_rad"),
                ("articulation_rad", "articulation_rad"),
            )
        )
    )


def trajectory(vehicle: VehicleConfig, manoeuvre: str, start: PlanarState, duration_s: float) -> Trajectory:
    """Integrate a manoeuvre from `start` for duration_s (kinematics: module docstring)."""
    if manoeuvre == "figure8_articulate":
        return _alternating(vehicle, start, duration_s)
    n = max(2, math.ceil(duration_s / INTEGRATION_DT_S) + 1)
    t = np.arange(n, dtype=np.float64) * INTEGRATION_DT_S
    x, y, psi, gamma = (np.empty(n) for _ in range(4))
    x[0], y[0], psi[0], gamma[0] = start.x_m, start.y_m, start.heading_rad, start.articulation_rad
    hitch_x, hitch_y = vehicle.hitch.position_in_tractor_m[:2]
    trailer_length = -vehicle.hitch.trailer_origin_in_hitch_m[0]
    if manoeuvre == "articulate":
        # Both bodies swing about a fixed hitch by half the articulation each.
        c, s = math.cos(start.heading_rad), math.sin(start.heading_rad)
        hitch_xy = np.array([start.x_m + c * hitch_x - s * hitch_y, start.y_m + s * hitch_x + c * hitch_y])
        # The sweep stays within +-ARTICULATE_LIMIT_DEG whatever the articulation it starts from.
        amplitude_rad = max(math.radians(ARTICULATE_LIMIT_DEG) - abs(start.articulation_rad), 0.0)
        gamma = start.articulation_rad + amplitude_rad * np.sin(2.0 * math.pi * t / ARTICULATE_PERIOD_S)
        psi = start.heading_rad - 0.5 * (gamma - start.articulation_rad)
        x = hitch_xy[0] - (np.cos(psi) * hitch_x - np.sin(psi) * hitch_y)
        y = hitch_xy[1] - (np.sin(psi) * hitch_x + np.cos(psi) * hitch_y)
        return Trajectory(t, x, y, psi, gamma)
    script = _script(manoeuvre)
    for k in range(n - 1):
        tk = float(t[k])
        v = script.speed(tk)
        # Planar kinematics: hitch velocity v_h = v u + omega perp(r_h); the trailer turns by the
        # hitch velocity's component across it over its length (no lateral slip at its axle):
        # psi_t' = (v (u . n_t) + omega (perp(r_h) . n_t)) / L = A + B omega, gamma' = A + (B - 1) omega.
        c, s = math.cos(psi[k]), math.sin(psi[k])
        psi_t = psi[k] + gamma[k]
        n_t = np.array([-math.sin(psi_t), math.cos(psi_t)])
        u = np.array([c, s])
        r_h = np.array([c * hitch_x - s * hitch_y, s * hitch_x + c * hitch_y])
        perp_r_h = np.array([-r_h[1], r_h[0]])
        A = v * float(u @ n_t) / trailer_length
        B = float(perp_r_h @ n_t) / trailer_length
        if script.yaw_rate is not None:
            omega = script.yaw_rate(tk)
        else:
            assert script.target_articulation is not None
            wanted = ARTICULATION_GAIN_PER_S * (script.target_articulation(tk) - gamma[k])
            omega = (wanted - A) / (B - 1.0)
        omega = max(-MAX_YAW_RATE_RAD_S, min(MAX_YAW_RATE_RAD_S, omega))
        x[k + 1] = x[k] + v * c * INTEGRATION_DT_S
        y[k + 1] = y[k] + v * s * INTEGRATION_DT_S
        psi[k + 1] = psi[k] + omega * INTEGRATION_DT_S
        gamma[k + 1] = gamma[k] + (A + (B - 1.0) * omega) * INTEGRATION_DT_S
    return Trajectory(t, x, y, psi, gamma)
