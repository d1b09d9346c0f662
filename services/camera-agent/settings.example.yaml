# camera-agent settings (README.md). One agent per camera: the same file serves all six, each agent
# started with HITCHVIEW_CAMERA=<id> (compose.yaml, services/services.yaml). Every field can be
# overridden by an environment variable HITCHVIEW_<FIELD>, e.g. HITCHVIEW_JPEG_QUALITY=80 or
# HITCHVIEW_SOURCE='{kind: device, device: /dev/video0}'.
# Relative paths are relative to the working directory (the project root; /opt/hitchview in the image).

# The vehicle: a shipped vehicle's name (sim-tractor-trailer, wheel-loader) or the path of a vehicle
# file. Its name goes into the keys; its camera gives the calibration, the mounting and the size
# every frame must have.
vehicle: sim-tractor-trailer
# The Zenoh router this service is a client of (multicast scouting is always off).
router: tcp/127.0.0.1:7447
# How long to keep trying to reach the router at start, s; null: until stopped.
connect_timeout_s: null
# With access control on: a credentials file holding this service's password under its name
# (deploy/security/README.md; compose sets HITCHVIEW_BUS_CREDENTIALS); null: none.
bus_credentials: null
# The name in health/<service> and alive/<service>; null: camera-agent-<camera>.
service_name: null

# The vehicle file's camera this agent serves (cam1..cam6).
camera: cam1
# Where the frames come from; {camera} is replaced by the camera id. One of:
#   {kind: stream, url: rtsp://127.0.0.1:8554/{camera}, delay_ms: 0}   RTSP / HTTP(S) (MJPEG), FFmpeg
#   {kind: device, device: /dev/video0, fourcc: MJPG, delay_ms: 0}     V4L2 (fourcc optional)
#   {kind: video, path: recordings/{camera}.mp4, fps: null, loop: true} a video file (fps null: its own)
#   {kind: folder, path: frames/{camera}, fps: 15.0, loop: true}        images (.jpg .jpeg .png .bmp), name order
# A live frame is stamped when grabbed, minus delay_ms (exposure and transfer before it arrived).
# The default points at an RTSP server on this host (e.g. mediamtx relaying the cameras); until
# it answers, the agent retries and says so in its health.
source: {kind: stream, url: "rtsp://127.0.0.1:8554/{camera}", delay_ms: 0.0}
# JPEG quality of the images encoded here, 1..100.
jpeg_quality: 90
# A source that delivers JPEG (MJPEG stream or video file, .jpg files) is published as its own
# bytes, never decoded or re-encoded (about 13 ms of CPU per 1080p frame saved); false re-encodes.
jpeg_passthrough: true
# The calibration and the mounting transform (static) are sent this often, Hz.
static_rate_hz: 1.0
# A live source: opening, and one frame, may take this long before it counts as lost, s.
open_timeout_s: 5.0
read_timeout_s: 2.0
# Reopening a lost source: the first wait, doubling up to the longest, s.
reconnect_min_s: 0.5
reconnect_max_s: 10.0
