"""A scenario = world + vehicle + manoeuvre + seed: frames of camera images, IMU CAN frames, ground truth.

Time: frame k is captured at start_stamp_ns + k / fps; the IMUs sample at their own rate (20 Hz,
each with a seeded phase) from the same start. All randomness comes from the seed: the world is
make_world(world, seed), the IMUs draw from numpy Generators seeded with (seed, IMU index), so the
same scenario renders byte-identical frames.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace

import can
import numpy as np
from numpy.typing import NDArray

from hitchview.config.vehicle import VehicleConfig
from hitchview.core.samples import ImuSample
from hitchview.core.vocabulary import NS_PER_S
from hitchview.sim.imu import (
    CPAC_RATE_HZ,
    TABLE_3_2_YAW_DRIFT_DEG_PER_MIN,
    SimImuConfig,
    SimulatedImu,
    sample_stamps_ns,
)
from hitchview.sim.motion import VehiclePose, pose_on_terrain, start_state, trajectory
from hitchview.sim.raycast import VehicleRaycaster, ground_truth_bev
from hitchview.sim.worlds import World, make_world

# 2023-11-14T22:13:20Z: a fixed start, so recordings are reproducible.
DEFAULT_START_STAMP_NS = 1_700_000_000 * NS_PER_S
# Each IMU's first sample lies somewhere in its first period (seeded), as free-running sensors do.
IMU_SALT = 1000


@dataclass(frozen=True)
class ScenarioConfig:
    """What to simulate. size: (width, height) of every camera image, None = the vehicle's own.

    start_articulation_deg: the articulation at t = 0 (None: the site's).
    imu_yaw_drift_deg_per_min: yaw drift per body's IMU (bodies not named: the CPAC's, Table 3.2).
    """

    world: str
    vehicle: VehicleConfig
    manoeuvre: str = "still"
    duration_s: float = 10.0
    fps: float = 10.0
    seed: int = 0
    site: str = "start"
    size: tuple[int, int] | None = None
    imu_dropout_probability: float = 0.0
    start_stamp_ns: int = DEFAULT_START_STAMP_NS
    threads: int = 2
    start_articulation_deg: float | None = None
    imu_yaw_drift_deg_per_min: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class SimFrame:
    """One frame: stamp, true poses, camera images (BGR) and the ground-truth BEV (+ ground mask)."""

    index: int
    stamp_ns: int
    pose: VehiclePose
    images: dict[str, NDArray[np.uint8]]
    truth_bev: NDArray[np.uint8]
    truth_mask: NDArray[np.uint8]


class Scenario:
    """Iterates a ScenarioConfig's frames; `imu_samples` / `can_frames` give the IMUs' output."""

    def __init__(self, config: ScenarioConfig) -> None:
        self.config = config
        self.world: World = make_world(config.world, config.seed)
        if config.site not in self.world.sites:
            raise ValueError(
                f"site {config.site!r}: world {config.world!r} has {', '.join(self.world.sites)}"
            )
        start = start_state(config.vehicle, self.world.sites[config.site])
        if config.start_articulation_deg is not None:
            start = replace(start, articulation_rad=math.radians(config.start_articulation_deg))
        self.trajectory = trajectory(config.vehicle, config.manoeuvre, start, config.duration_s)
        self._raycaster: VehicleRaycaster | None = None
        # The IMUs of the last imu_samples() call: their yaw errors are the truth of a bias estimate.
        self.sampled_imus: list[SimulatedImu] = []

    @property
    def vehicle(self) -> VehicleConfig:
        return self.config.vehicle

    @property
    def frame_count(self) -> int:
        return math.floor(self.config.duration_s * self.config.fps + 1e-9) + 1

    def stamp_ns(self, index: int) -> int:
        return self.config.start_stamp_ns + round(index * NS_PER_S / self.config.fps)

    def pose_at_ns(self, stamp_ns: int) -> VehiclePose:
        t_s = (stamp_ns - self.config.start_stamp_ns) / NS_PER_S
        return pose_on_terrain(self.world, self.vehicle, self.trajectory.at(t_s))

    @property
    def raycaster(self) -> VehicleRaycaster:
        if self._raycaster is None:
            self._raycaster = VehicleRaycaster(
                self.world, self.vehicle, self.config.size, self.config.threads
            )
        return self._raycaster

    def frame(self, index: int) -> SimFrame:
        stamp_ns = self.stamp_ns(index)
        pose = self.pose_at_ns(stamp_ns)
        images = self.raycaster.render(pose)
        truth_bev, truth_mask = ground_truth_bev(self.world, self.vehicle, pose)
        return SimFrame(index, stamp_ns, pose, images, truth_bev, truth_mask)

    def frames(self) -> Iterator[SimFrame]:
        for index in range(self.frame_count):
            yield self.frame(index)

    def imus(self) -> list[SimulatedImu]:
        """Fresh simulated IMUs of the vehicle config (one per `imus` entry), seeded."""
        out = []
        for i, imu in enumerate(self.vehicle.imus):
            rng = np.random.default_rng([self.config.seed, IMU_SALT + i])
            drift = self.config.imu_yaw_drift_deg_per_min
            cfg = SimImuConfig(
                source_address=imu.source_address,
                body=imu.body,
                dropout_probability=self.config.imu_dropout_probability,
                R_body_from_imu=imu.R_body_from_imu,
                yaw_drift_deg_per_min=drift.get(imu.body, TABLE_3_2_YAW_DRIFT_DEG_PER_MIN),
            )
            out.append(SimulatedImu(cfg, rng))
        return out

    def imu_samples(self) -> list[ImuSample]:
        """Every IMU's samples over the scenario, in time order (dropouts left out)."""
        samples: list[ImuSample] = []
        self.sampled_imus = self.imus()
        for i, imu in enumerate(self.sampled_imus):
            phase_rng = np.random.default_rng([self.config.seed, IMU_SALT + i, 1])
            phase_ns = int(phase_rng.integers(0, round(NS_PER_S / CPAC_RATE_HZ)))
            stamps = sample_stamps_ns(
                self.config.start_stamp_ns + phase_ns, self.config.duration_s, imu.config.rate_hz
            )
            for stamp_ns in stamps:
                if stamp_ns > self.config.start_stamp_ns + round(self.config.duration_s * NS_PER_S):
                    break
                pose = self.pose_at_ns(int(stamp_ns))
                T = pose.T_world_from_tractor if imu.config.body == "tractor" else pose.T_world_from_trailer
                sample = imu.measure(int(stamp_ns), T[:3, :3])
                if sample is not None:
                    samples.append(sample)
        samples.sort(key=lambda s: (s.stamp_ns, s.source_address))
        return samples

    def can_frames(self) -> list[can.Message]:
        """The IMUs' J1939 frames (VDS then VDS2 per sample), in time order."""
        sources = {imu.config.source_address: imu for imu in self.imus()}
        frames = [
            frame for sample in self.imu_samples() for frame in sources[sample.source_address].frames(sample)
        ]
        frames.sort(key=lambda f: (f.timestamp, f.arbitration_id))
        return frames

    def close(self) -> None:
        if self._raycaster is not None:
            self._raycaster.close()
