# bev-renderer settings (README.md). Every field can be overridden by an environment variable
# HITCHVIEW_<FIELD>, e.g. HITCHVIEW_ROUTER=tcp/192.168.1.10:7447 or HITCHVIEW_PLANE_MODE=flat.
# Relative paths are relative to the working directory (the project root; /opt/hitchview in the image).

# The vehicle: a shipped vehicle's name (sim-tractor-trailer, wheel-loader) or the path of a vehicle
# file. Its name goes into the keys; its cameras are read and its BEV grid is rendered.
vehicle: sim-tractor-trailer
# The Zenoh router this service is a client of (multicast scouting is always off).
router: tcp/127.0.0.1:7447
# How long to keep trying to reach the router at start, s; null: until stopped (the router may
# start after the service).
connect_timeout_s: null
# With access control on: a credentials file holding this service's password under its name
# (deploy/security/README.md; compose sets HITCHVIEW_BUS_CREDENTIALS); null: none.
bus_credentials: null

# BEV frames per second (at most; a tick without a new camera frame renders nothing).
rate_hz: 15.0
# Encoding of bev/image: jpeg | png; JPEG quality 1..100.
image_format: jpeg
jpeg_quality: 90
# Fused orientations kept behind the newest, s.
orientation_history_s: 2.0
# The orientation is carried at most this far past the fused outputs (at their rate), ms; beyond,
# the nearest output is used and health says so.
max_extrapolation_ms: 100.0

# The renderer (hitchview.bev.renderer.BevSettings); the values below are its defaults.
# Ground model: flat (one plane) | tilted (each body its own plane) | auto (tilted above the threshold).
plane_mode: tilted
auto_tilt_threshold_deg: 0.5
# Width of the feathered blend between two cameras, m.
blend_width_m: 0.6
# Photometric gains between cameras, and the weight of the newest gains.
gain_compensation: true
gain_smoothing: 0.3
# Draw the bodies' outlines.
draw_vehicle: true
# Threads rendering row blocks in parallel.
worker_threads: 2
# A frame older than this behind the newest frame of a render is stale (left out), ms.
max_age_ms: 200.0
# Decode scales keep the ground's detail within this distance of the vehicle, m.
near_field_m: 3.0
# Decode scale of every camera (1, 2, 4, 8); null: the renderer's choice per camera.
decode_scale: null
