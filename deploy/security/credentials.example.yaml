# The bus's users and passwords, for `hitchview router --access-control FILE` (compose:
# HITCHVIEW_ACCESS_CONTROL=path/to/your/copy). Copy it, replace every password (e.g. with
# `openssl rand -base64 24`), keep the copy out of git and readable only by the deployment
# (chmod 600). Format: deploy/security/README.md.

# Optional: give rights only to the service list's entries of this profile (vehicle, sim, replay).
# On a real vehicle set `profile: vehicle` and drop the sim and replay users: then only the
# can-gateway may put CAN frames and only the camera agents camera images.
# profile: vehicle

# One user per entry of services/services.yaml, named as the entry: it may put only on the entry's
# `publishes` keys and its own health/, log/ and alive/ keys.
services:
  can-gateway: change-me-can-gateway
  visual-estimator: change-me-visual-estimator
  orientation-fusion: change-me-orientation-fusion
  camera-agent-cam1: change-me-camera-agent-cam1
  camera-agent-cam2: change-me-camera-agent-cam2
  camera-agent-cam3: change-me-camera-agent-cam3
  camera-agent-cam4: change-me-camera-agent-cam4
  camera-agent-cam5: change-me-camera-agent-cam5
  camera-agent-cam6: change-me-camera-agent-cam6
  bev-renderer: change-me-bev-renderer
  sim: change-me-sim
  recorder: change-me-recorder
  replay: change-me-replay

# Read-only users (third-party viewers, Foxglove bridges, `hitchview view`): they may subscribe to
# everything under hitchview/** and put nothing.
readers:
  viewer: change-me-viewer

# Other ECUs' routers that link to this one (hitchview router --connect ... --link-user NAME on
# theirs): they may put and declare anything under hitchview/**; each applies its own list to its
# own clients.
# routers:
#   ecu-rear: change-me-ecu-rear
