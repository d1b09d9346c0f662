"""Reference figures from the seed thesis (../shared/seeds/), used by the simulator, tests and benchmarks."""

from __future__ import annotations

# The seed's Tables 4.1-4.3: world roll, pitch, yaw (deg) of tractor and trailer.
SEED_ORIENTATIONS_DEG: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "table_4_1_flat": ((-0.001227, 0.001932, 0.0), (-1.267520, 0.013200, -30.264430)),
    "table_4_2_tilted_road": ((6.1245, 4.5596, 0.0), (5.5999, -0.2071, 33.8491)),
    "table_4_3_hill": ((10.986900, -2.426951, 0.0), (8.842300, -5.557131, 14.719390)),
}
