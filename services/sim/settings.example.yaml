# sim settings (README.md). Every field can be overridden by an environment variable
# HITCHVIEW_<FIELD>, e.g. HITCHVIEW_ROUTER=tcp/192.168.1.10:7447 or HITCHVIEW_SIZE='[480, 480]'.

# The vehicle: a shipped vehicle's name (sim-tractor-trailer, wheel-loader) or the path of a vehicle
# file. Its name goes into the keys; its cameras are rendered and its IMUs simulated.
vehicle: sim-tractor-trailer
# The Zenoh router this service is a client of (multicast scouting is always off).
router: tcp/127.0.0.1:7447
# How long to keep trying to reach the router at start, s; null: until stopped.
connect_timeout_s: null
# With access control on: a credentials file holding this service's password under its name
# (deploy/security/README.md; compose sets HITCHVIEW_BUS_CREDENTIALS); null: none.
bus_credentials: null

# The world (parking, tilted_road, hill, crest, bare), the manoeuvre (still, straight, articulate,
# figure8, reverse_park, figure8_articulate) and the world's site the vehicle starts at.
world: parking
manoeuvre: figure8
site: start
# Camera frames per second (the sim vehicle's cameras: 10).
fps: 10.0
# Length of the drive, s; after it the service stops. 0: until stopped, in laps of lap_s.
duration_s: 0.0
# One lap when duration_s is 0, s: the drive starts again from the site (time and IMU drift run on);
# null: the manoeuvre's own cycle (figure8: one whole 8, ~58.6 s; articulate: 12 s; else 60 s).
lap_s: null
# Seed of the world's texture and the IMUs' noise.
seed: 0
# Camera image size [width, height]; null: the vehicle's own (480x480 for the sim vehicle).
size: null
jpeg_quality: 90
# The remote bus the IMUs' raw J1939 frames go on (can/<bus>/frames), as the can-gateway reads it.
bus: can0
# Ground-truth BEV images per second (truth/bev/image); 0: none (each costs ~50 ms).
truth_bev_hz: 1.0
# Probability that an IMU sample is lost (both frames).
imu_dropout_probability: 0.0
# Threads of the ray caster.
render_threads: 2
# Render and publish the cameras (images, calibrations, mountings); false: only the IMUs' CAN
# frames and the truth, while camera agents publish the cameras (e.g. frames rendered beforehand).
cameras: true
