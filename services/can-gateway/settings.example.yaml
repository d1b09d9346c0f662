# can-gateway settings (README.md). Every field can be overridden by an environment variable
# HITCHVIEW_<FIELD>, e.g. HITCHVIEW_ROUTER=tcp/192.168.1.10:7447 or
# HITCHVIEW_INPUT='{kind: interface, interface: socketcan, channel: can0}'.
# Relative paths are relative to the working directory (the project root; /opt/hitchview in the image).

# The vehicle: a shipped vehicle's name (sim-tractor-trailer, wheel-loader) or the path of a vehicle
# file. Its name goes into the keys; its IMUs (J1939 source addresses, mountings) are decoded.
vehicle: sim-tractor-trailer
# The Zenoh router this service is a client of (multicast scouting is always off).
router: tcp/127.0.0.1:7447
# How long to keep trying to reach the router at start, s; null: until stopped (the router may
# start after the service).
connect_timeout_s: null
# With access control on: a credentials file holding this service's password under its name
# (deploy/security/README.md; compose sets HITCHVIEW_BUS_CREDENTIALS); null: none.
bus_credentials: null

# Where the CAN frames come from, one of:
#   {kind: interface, interface: socketcan, channel: can0}   a python-can bus
#   {kind: log, path: drive.log, realtime: false}            a candump .log / .asc / .blf file
#   {kind: remote, bus: can0}                                 CanFrameBatches on hitchview/<vehicle>/can/<bus>/frames
# The remote bus needs no CAN hardware: the simulator, a replay or another gateway publishes it.
input:
  kind: remote
  bus: can0

# The bus name in can/<bus>/frames; null: the channel (interface), can0 (log), the remote bus.
bus: null
# Stop after this many seconds; null: until stopped or the input ends.
max_seconds: null
# Before reading the input, wait up to this long for subscribers of the outputs, s.
wait_subscribers_s: 0.0
