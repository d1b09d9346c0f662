# orientation-fusion settings (README.md). Every field can be overridden by an environment variable
# HITCHVIEW_<FIELD>, e.g. HITCHVIEW_ROUTER=tcp/192.168.1.10:7447 or HITCHVIEW_INIT_YAW_FROM_VISUAL=false.
# Relative paths are relative to the working directory (the project root; /opt/hitchview in the image).

# The vehicle: a shipped vehicle's name (sim-tractor-trailer, wheel-loader) or the path of a vehicle
# file. Its name goes into the keys; it needs an IMU on the tractor and one on the trailer.
vehicle: sim-tractor-trailer
# The Zenoh router this service is a client of (multicast scouting is always off).
router: tcp/127.0.0.1:7447
# How long to keep trying to reach the router at start, s; null: until stopped (the router may
# start after the service).
connect_timeout_s: null
# With access control on: a credentials file holding this service's password under its name
# (deploy/security/README.md; compose sets HITCHVIEW_BUS_CREDENTIALS); null: none.
bus_credentials: null

# FusedOrientation and tf per second.
rate_hz: 50.0
# An IMU stamp this far (s) before or after the newest one (a replay started again, a long outage)
# restarts the filter.
restart_gap_s: 2.0
# A visual estimate stamped more than this (s) ahead of the IMUs' timeline is dropped (a wrong clock).
visual_max_lead_s: 0.5
# An IMU sample waits at most this far (s) behind the newest one for the other body's of its time
# (the two keys' samples can arrive interleaved in any order).
imu_reorder_window_s: 0.2

# The filter (hitchview.fusion.filter.FusionConfig); the values below are its defaults, except
# init_yaw_from_visual (the library's default is false).
# Start-up: wait (status initialising) for a visual estimate of at least visual_init_min_confidence
# and start at its articulation; straight after visual_init_timeout_s without one. false: straight.
init_yaw_from_visual: true
visual_init_min_confidence: 0.5
visual_init_timeout_s: 10.0
# Motion model (damped spring; per second, times dt) and process noise densities.
roll_pitch_stiffness_per_s2: 0.5
roll_pitch_damping_per_s: 2.0
yaw_damping_per_s: 0.2
angle_noise_deg_per_sqrt_s: 0.02
rate_noise_deg_s_per_sqrt_s: 2.0
bias_noise_deg_per_sqrt_s: 0.036
# IMU noise of the relative roll, pitch, yaw (the seed's Table 3.3).
imu_sigma_deg: [0.0081805, 0.0081805, 0.0924528]
# Visual noise of an estimate without a covariance: this / sqrt(confidence); below
# visual_min_confidence an estimate is dropped.
visual_sigma_at_full_confidence_deg: 1.0
visual_min_confidence: 0.05
# Mahalanobis gate of the visual innovation (chi-square, 3 dof, 99.9 %); after this many rejections
# in a row the next estimate is applied anyway.
visual_gate_chi2: 16.266
visual_gate_reset_count: 10
# Two IMU samples pair when at most this far apart (s); the older is carried to the newer's stamp at
# its body's rate from a previous sample at most imu_rate_max_gap_s older.
imu_pair_max_skew_s: 0.04
imu_rate_max_gap_s: 0.15
# Late visual estimates up to this old (s) are applied at their stamp (history and replay).
history_length_s: 2.0
# Status: degraded without an accepted visual estimate for visual_timeout_s or an IMU silent for
# imu_degraded_after_s; stale when an IMU is silent for imu_stale_after_s (s).
visual_timeout_s: 5.0
imu_degraded_after_s: 0.2
imu_stale_after_s: 1.0
# Start-up sigmas: the straight start's yaw, and the rates.
straight_start_yaw_sigma_deg: 1.0
initial_rate_sigma_deg_s: 2.0
