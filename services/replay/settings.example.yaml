# replay settings (README.md). Every field can be overridden by an environment variable
# HITCHVIEW_<FIELD>, e.g. HITCHVIEW_PATH=/data/drive.mcap or HITCHVIEW_RATE=2.
# Relative paths are relative to the working directory (the project root; /opt/hitchview in the image).

# The vehicle: a shipped vehicle's name or the path of a vehicle file. Only its name is used, for the
# replay's own health/alive keys; the messages go on the recorded topics as they are.
vehicle: sim-tractor-trailer
# The Zenoh router this service is a client of (multicast scouting is always off).
router: tcp/127.0.0.1:7447
# How long to keep trying to reach the router at start, s; null: until stopped.
connect_timeout_s: null
# With access control on: a credentials file holding this service's password under its name
# (deploy/security/README.md; compose sets HITCHVIEW_BUS_CREDENTIALS); null: none.
bus_credentials: null

# The recording (hitchview sim render, the recorder, the demo).
path: recordings/drive.mcap
# Speed of the timeline: 1.0 real time, 2.0 twice as fast, 0 as fast as possible.
rate: 1.0
# Start over after the last message.
loop: false
# Zenoh key expressions: a channel is replayed when its topic intersects one of them. A recording of
# the whole vehicle holds the services' health too; name the sensor keys to replay only those, e.g.
# [hitchview/*/camera/**, hitchview/*/can/**, hitchview/*/tf].
keys: ["hitchview/**"]
# For each channel, its first message waits up to this long for a subscriber, s (0: no wait).
wait_subscribers_s: 0.0
