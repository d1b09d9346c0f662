# visual-estimator settings (README.md). Every field can be overridden by an environment variable
# HITCHVIEW_<FIELD>, e.g. HITCHVIEW_ROUTER=tcp/192.168.1.10:7447 or HITCHVIEW_METHOD=epipolar.
# Relative paths are relative to the working directory (the project root; /opt/hitchview in the image).

# The vehicle: a shipped vehicle's name (sim-tractor-trailer, wheel-loader) or the path of a vehicle
# file. Its name goes into the keys; its visual_pairs say which cameras are read.
vehicle: sim-tractor-trailer
# The Zenoh router this service is a client of (multicast scouting is always off).
router: tcp/127.0.0.1:7447
# How long to keep trying to reach the router at start, s; null: until stopped (the router may
# start after the service).
connect_timeout_s: null
# With access control on: a credentials file holding this service's password under its name
# (deploy/security/README.md; compose sets HITCHVIEW_BUS_CREDENTIALS); null: none.
bus_credentials: null

# Estimates per second (at most; fewer when the cameras are slower).
rate_hz: 5.0
# A frame set's capture stamps lie within this many milliseconds of each other.
max_skew_ms: 50.0

# The estimator (hitchview.visual.estimator.VisualEstimatorSettings); the values below are its defaults.
# Per-pair method: topdown | epipolar | essential | homography. Features: orb | sift | akaze.
method: topdown
features: orb
max_features: 1500
# Descriptor matching: Lowe's ratio test, mutual-best check.
ratio_test: 0.8
cross_check: true
# A pair with fewer matches or inliers, or a lower inlier ratio, declines.
min_matches: 12
min_inliers: 10
min_inlier_ratio: 0.25
# RANSAC threshold of the image-space methods, pixels of the decoded image.
ransac_threshold_px: 1.5
# The top-down grid: cell size (m), RANSAC threshold (cells), extent around the hitch (m).
topdown_m_per_px: 0.04
topdown_threshold_cells: 3.0
topdown_half_length_m: 6.0
topdown_lateral_m: [0.5, 6.0]
# Decode scale of the images (1, 2, 4, 8); null: the coarsest that keeps the grid's detail.
decode_scale: null
# Combination of the pairs and the temporal prior.
huber_threshold_sigmas: 2.0
pair_sigma_floor_deg: 0.05
prior_max_age_s: 1.0
articulation_rate_max_deg_s: 30.0
prior_gate_sigmas: 3.0
max_disagreement_sigmas: 4.0
min_disagreement_deg: 2.0
# Confidence 1 at or below this yaw sigma; confident at or below confident_max_sigma_deg.
full_confidence_sigma_deg: 0.5
confident_max_sigma_deg: 1.0
