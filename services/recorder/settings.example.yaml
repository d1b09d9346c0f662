# recorder settings (README.md). Every field can be overridden by an environment variable
# HITCHVIEW_<FIELD>, e.g. HITCHVIEW_OUTPUT=/data/drive.mcap or HITCHVIEW_KEYS='[hitchview/*/camera/**]'.
# Relative paths are relative to the working directory (the project root; /opt/hitchview in the image).

# The vehicle: a shipped vehicle's name or the path of a vehicle file; its name is in the keys.
vehicle: sim-tractor-trailer
# The Zenoh router this service is a client of (multicast scouting is always off).
router: tcp/127.0.0.1:7447
# How long to keep trying to reach the router at start, s; null: until stopped.
connect_timeout_s: null
# With access control on: a credentials file holding this service's password under its name
# (deploy/security/README.md; compose sets HITCHVIEW_BUS_CREDENTIALS); null: none.
bus_credentials: null

# Zenoh key expressions to record; null: everything of the vehicle (hitchview/<vehicle>/**).
keys: null
# The recording: a file ending in .mcap, or a directory (the file is {vehicle}-{time}.mcap in it);
# {vehicle} and {time} (UTC start, e.g. 20240131T120000Z) are filled in. An existing file is an error.
output: recordings/{vehicle}-{time}.mcap
# MCAP chunk compression: zstd, lz4 or none.
compression: zstd
# Chunk size, bytes: at most this much is lost when the process is killed without SIGTERM.
chunk_size_bytes: 4194304
# Samples waiting for the writer; beyond that a sample is dropped and counted (queue_overflow).
queue_depth: 2000
