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
# MCAP chunk compression: lz4, zstd or none. lz4: the JPEG images (most of the bytes) do not
# compress, and lz4 costs far less CPU on them than zstd (README.md).
compression: lz4
# A chunk closes at this size, bytes, or flush_period_s after its first message, whichever comes first.
chunk_size_bytes: 4194304
# How long a chunk stays open at most, s: what a SIGKILL or a power loss may cost.
flush_period_s: 1.0
# fsync the file each time a chunk closes (true: a power loss also costs at most the open chunk).
fsync: true
# Split the recording into <stem>-0000.mcap, <stem>-0001.mcap, ... of about this many MB
# (10^6 bytes) or this many seconds each; null: one file.
split_size_mb: null
split_duration_s: null
# Stop recording, the file finished (summary, index), once the disk has less than this free, MB:
# room for a chunk and the summary. 0: write until a write fails (the file is then finished in place).
min_free_mb: 32
# Samples waiting for the writer; beyond that a sample is dropped and counted (queue_overflow).
queue_depth: 2000
