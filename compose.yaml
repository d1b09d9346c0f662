# The HitchView stack. `deploy/docker/build-images.sh` builds the image offline first;
# `make compose-test` brings it up for real and checks it over 127.0.0.1.
#
#   docker compose --profile sim up -d        the simulated vehicle in place of the cameras and the CAN bus
#   docker compose --profile vehicle up -d    a real vehicle: its six cameras, its CAN bus
#   HITCHVIEW_PATH=recordings/FILE.mcap docker compose --profile replay up -d   a recording instead of both
#
# Every service runs as services/services.yaml says (tests/services/test_service_list.py keeps the
# two equal): its command, its variables, and its profiles. An entry of every profile (the router,
# the can-gateway, the estimators, the bev-renderer, the recorder) has no `profiles:` and runs in
# each; the camera agents run only with --profile vehicle, the sim only with --profile sim, the
# replay only with --profile replay. Without a --profile only the common services start.
#
# Host networking: Zenoh talks over the host's interfaces as in the tests, and a real vehicle needs
# the host network for SocketCAN anyway. Multicast scouting is off in every service; endpoints are
# explicit: every service is a client of the router (HITCHVIEW_ROUTER, default tcp/127.0.0.1:7447).
#
# The vehicle: one vehicle file for the whole stack, HITCHVIEW_VEHICLE_FILE on the host (default the
# shipped sim-tractor-trailer, which the sim simulates), mounted read-only into every service at
# /etc/hitchview/vehicle.yaml; HITCHVIEW_VEHICLE points every service's settings at it. On a vehicle
# put the variables into a `.env` file beside this one, e.g.
#   HITCHVIEW_VEHICLE_FILE=/etc/hitchview/wheel-loader.yaml
#   HITCHVIEW_CAN_INPUT={kind: interface, interface: socketcan, channel: can0}
#   HITCHVIEW_SOURCE=...   (see services/camera-agent/README.md)
# (a missing HITCHVIEW_VEHICLE_FILE would be mounted as an empty folder: the services then stop with
# a one-line error naming /etc/hitchview/vehicle.yaml).
#
# Access control (off by default): HITCHVIEW_ACCESS_CONTROL=/path/to/credentials.yaml (a copy of
# deploy/security/credentials.example.yaml with real passwords) turns it on. The router then
# requires a user and password of every session and lets each service put only on its keys of
# services/services.yaml (`publishes`); every service, and its health check, authenticates with
# the file, mounted read-only at /etc/hitchview/credentials.yaml (deploy/security/README.md).
#
# Health: every service reports a ServiceHealth on hitchview/<vehicle>/health/<name> each second;
# its health check (`hitchview health NAME`, run as the module to start quickly) is healthy while a
# report comes within 5 s saying STARTING, OK or DEGRADED. Restart: unless-stopped; the replay "no"
# (it ends with its recording).
name: hitchview

x-router-endpoint: &router_endpoint "${HITCHVIEW_ROUTER:-tcp/127.0.0.1:7447}"
x-vehicle-file: &vehicle_file "${HITCHVIEW_VEHICLE_FILE:-./shared/hitchview/config/vehicles/sim-tractor-trailer.yaml}:/etc/hitchview/vehicle.yaml:ro"
# While access control is off the example is mounted and unused (an empty path in the variables).
x-credentials-file: &credentials_file "${HITCHVIEW_ACCESS_CONTROL:-./deploy/security/credentials.example.yaml}:/etc/hitchview/credentials.yaml:ro"
x-credentials-path: &credentials_path "${HITCHVIEW_ACCESS_CONTROL:+/etc/hitchview/credentials.yaml}"

# What every service of the list sets: the stack's router and the mounted vehicle file.
x-environment: &environment
  HITCHVIEW_ROUTER: *router_endpoint
  HITCHVIEW_VEHICLE: /etc/hitchview/vehicle.yaml
  HITCHVIEW_BUS_CREDENTIALS: *credentials_path

# When a service's health is checked (a check costs about 0.7 s of CPU). start_interval needs
# Docker Engine 25 or later; older engines check every interval from the start.
x-health-timing: &health_timing
  interval: 30s
  timeout: 15s
  start_period: 120s
  start_interval: 2s
  retries: 3

x-hitchview: &hitchview
  image: hitchview:0.1.0
  network_mode: host
  restart: unless-stopped
  depends_on:
    router:
      condition: service_healthy

services:
  router:
    image: hitchview:0.1.0
    network_mode: host
    restart: unless-stopped
    command: ["router", "--listen", *router_endpoint, "--services", "services/services.yaml"]
    volumes:
      - *credentials_file
    environment:
      HITCHVIEW_ACCESS_CONTROL: *credentials_path
      # More endpoints to listen on, e.g. tcp/192.168.1.10:7447 on the vehicle network for services
      # on other ECUs (README.md, Across ECUs); empty: loopback only.
      HITCHVIEW_ROUTER_LISTEN: "${HITCHVIEW_ROUTER_LISTEN:-}"
    healthcheck:
      # Healthy once the router accepts TCP connections on its endpoint (tcp/HOST:PORT).
      test:
        - CMD
        - python3
        - -c
        - "import socket, sys; host, port = sys.argv[1].split('/', 1)[1].rsplit(':', 1); socket.create_connection((host, int(port)), 1).close()"
        - *router_endpoint
      interval: 10s
      start_period: 30s
      start_interval: 1s
      retries: 3

  can-gateway:
    <<: *hitchview
    # Reads the remote bus can0 (CanFrameBatches on Zenoh: the simulator, a replay or an ECU's
    # gateway), so it runs without CAN hardware; on a vehicle with SocketCAN set HITCHVIEW_CAN_INPUT,
    # e.g. '{kind: interface, interface: socketcan, channel: can0}' (the host network shows can0).
    entrypoint: ["python3", "services/can-gateway/main.py"]
    command: ["--settings", "services/can-gateway/settings.example.yaml"]
    volumes:
      - *vehicle_file
      - *credentials_file
    environment:
      <<: *environment
      HITCHVIEW_INPUT: "${HITCHVIEW_CAN_INPUT:-{kind: remote, bus: can0}}"
    healthcheck:
      <<: *health_timing
      test: ["CMD", "python3", "-m", "hitchview.commands.health", "can-gateway",
             "--router", *router_endpoint, "--vehicle", /etc/hitchview/vehicle.yaml, "--timeout", "5"]

  visual-estimator:
    <<: *hitchview
    # Reads the paired side cameras' images (camera agents, the simulator or a replay) and
    # publishes the visual articulation estimate for orientation-fusion.
    entrypoint: ["python3", "services/visual-estimator/main.py"]
    command: ["--settings", "services/visual-estimator/settings.example.yaml"]
    volumes:
      - *vehicle_file
      - *credentials_file
    environment:
      <<: *environment
    healthcheck:
      <<: *health_timing
      test: ["CMD", "python3", "-m", "hitchview.commands.health", "visual-estimator",
             "--router", *router_endpoint, "--vehicle", /etc/hitchview/vehicle.yaml, "--timeout", "5"]

  orientation-fusion:
    <<: *hitchview
    # Fuses the two IMUs (can-gateway) and the visual estimate (visual-estimator) into
    # orientation/fused and tf for the bev-renderer.
    entrypoint: ["python3", "services/orientation-fusion/main.py"]
    command: ["--settings", "services/orientation-fusion/settings.example.yaml"]
    volumes:
      - *vehicle_file
      - *credentials_file
    environment:
      <<: *environment
    healthcheck:
      <<: *health_timing
      test: ["CMD", "python3", "-m", "hitchview.commands.health", "orientation-fusion",
             "--router", *router_endpoint, "--vehicle", /etc/hitchview/vehicle.yaml, "--timeout", "5"]

  bev-renderer:
    <<: *hitchview
    # Renders the BEV from every camera's images (camera agents, the simulator or a replay) and the
    # fused orientation (orientation-fusion; flat until it comes).
    entrypoint: ["python3", "services/bev-renderer/main.py"]
    command: ["--settings", "services/bev-renderer/settings.example.yaml"]
    volumes:
      - *vehicle_file
      - *credentials_file
    environment:
      <<: *environment
    healthcheck:
      <<: *health_timing
      test: ["CMD", "python3", "-m", "hitchview.commands.health", "bev-renderer",
             "--router", *router_endpoint, "--vehicle", /etc/hitchview/vehicle.yaml, "--timeout", "5"]

  recorder:
    <<: *hitchview
    # Everything of the vehicle into recordings/ (a volume keeps it beyond the container).
    entrypoint: ["python3", "services/recorder/main.py"]
    command: ["--settings", "services/recorder/settings.example.yaml"]
    volumes:
      - *vehicle_file
      - *credentials_file
      - ${HITCHVIEW_RECORDINGS:-./recordings}:/opt/hitchview/recordings
    environment:
      <<: *environment
    healthcheck:
      <<: *health_timing
      test: ["CMD", "python3", "-m", "hitchview.commands.health", "recorder",
             "--router", *router_endpoint, "--vehicle", /etc/hitchview/vehicle.yaml, "--timeout", "5"]

  camera-agent-cam1:
    <<: *hitchview
    # One camera agent per camera of the vehicle: one service folder, its camera set by
    # HITCHVIEW_CAMERA (the list's `environment`). Only on a vehicle: it reads the camera that
    # HITCHVIEW_SOURCE names (default: the example's RTSP server on this host; without it the agent
    # keeps retrying and reports DEGRADED).
    profiles: [vehicle]
    entrypoint: ["python3", "services/camera-agent/main.py"]
    command: ["--settings", "services/camera-agent/settings.example.yaml"]
    volumes:
      - *vehicle_file
      - *credentials_file
    environment:
      <<: *environment
      HITCHVIEW_CAMERA: cam1
    healthcheck:
      <<: *health_timing
      test: ["CMD", "python3", "-m", "hitchview.commands.health", "camera-agent-cam1",
             "--router", *router_endpoint, "--vehicle", /etc/hitchview/vehicle.yaml, "--timeout", "5"]

  camera-agent-cam2:
    <<: *hitchview
    # As camera-agent-cam1, for cam2.
    profiles: [vehicle]
    entrypoint: ["python3", "services/camera-agent/main.py"]
    command: ["--settings", "services/camera-agent/settings.example.yaml"]
    volumes:
      - *vehicle_file
      - *credentials_file
    environment:
      <<: *environment
      HITCHVIEW_CAMERA: cam2
    healthcheck:
      <<: *health_timing
      test: ["CMD", "python3", "-m", "hitchview.commands.health", "camera-agent-cam2",
             "--router", *router_endpoint, "--vehicle", /etc/hitchview/vehicle.yaml, "--timeout", "5"]

  camera-agent-cam3:
    <<: *hitchview
    # As camera-agent-cam1, for cam3.
    profiles: [vehicle]
    entrypoint: ["python3", "services/camera-agent/main.py"]
    command: ["--settings", "services/camera-agent/settings.example.yaml"]
    volumes:
      - *vehicle_file
      - *credentials_file
    environment:
      <<: *environment
      HITCHVIEW_CAMERA: cam3
    healthcheck:
      <<: *health_timing
      test: ["CMD", "python3", "-m", "hitchview.commands.health", "camera-agent-cam3",
             "--router", *router_endpoint, "--vehicle", /etc/hitchview/vehicle.yaml, "--timeout", "5"]

  camera-agent-cam4:
    <<: *hitchview
    # As camera-agent-cam1, for cam4.
    profiles: [vehicle]
    entrypoint: ["python3", "services/camera-agent/main.py"]
    command: ["--settings", "services/camera-agent/settings.example.yaml"]
    volumes:
      - *vehicle_file
      - *credentials_file
    environment:
      <<: *environment
      HITCHVIEW_CAMERA: cam4
    healthcheck:
      <<: *health_timing
      test: ["CMD", "python3", "-m", "hitchview.commands.health", "camera-agent-cam4",
             "--router", *router_endpoint, "--vehicle", /etc/hitchview/vehicle.yaml, "--timeout", "5"]

  camera-agent-cam5:
    <<: *hitchview
    # As camera-agent-cam1, for cam5.
    profiles: [vehicle]
    entrypoint: ["python3", "services/camera-agent/main.py"]
    command: ["--settings", "services/camera-agent/settings.example.yaml"]
    volumes:
      - *vehicle_file
      - *credentials_file
    environment:
      <<: *environment
      HITCHVIEW_CAMERA: cam5
    healthcheck:
      <<: *health_timing
      test: ["CMD", "python3", "-m", "hitchview.commands.health", "camera-agent-cam5",
             "--router", *router_endpoint, "--vehicle", /etc/hitchview/vehicle.yaml, "--timeout", "5"]

  camera-agent-cam6:
    <<: *hitchview
    # As camera-agent-cam1, for cam6.
    profiles: [vehicle]
    entrypoint: ["python3", "services/camera-agent/main.py"]
    command: ["--settings", "services/camera-agent/settings.example.yaml"]
    volumes:
      - *vehicle_file
      - *credentials_file
    environment:
      <<: *environment
      HITCHVIEW_CAMERA: cam6
    healthcheck:
      <<: *health_timing
      test: ["CMD", "python3", "-m", "hitchview.commands.health", "camera-agent-cam6",
             "--router", *router_endpoint, "--vehicle", /etc/hitchview/vehicle.yaml, "--timeout", "5"]

  sim:
    <<: *hitchview
    # The simulated vehicle in real time, in place of the cameras and the CAN bus: camera images,
    # the IMUs' raw frames on the remote bus can0 (the can-gateway decodes them) and the ground truth.
    profiles: [sim]
    entrypoint: ["python3", "services/sim/main.py"]
    command: ["--settings", "services/sim/settings.example.yaml"]
    volumes:
      - *vehicle_file
      - *credentials_file
    environment:
      <<: *environment
    healthcheck:
      <<: *health_timing
      test: ["CMD", "python3", "-m", "hitchview.commands.health", "sim",
             "--router", *router_endpoint, "--vehicle", /etc/hitchview/vehicle.yaml, "--timeout", "5"]

  replay:
    <<: *hitchview
    # A recording instead of the cameras and the sim (HITCHVIEW_PATH=recordings/FILE.mcap): a
    # replay beside the sim would publish two drives on the same keys. It ends with the recording.
    profiles: [replay]
    restart: "no"
    entrypoint: ["python3", "services/replay/main.py"]
    command: ["--settings", "services/replay/settings.example.yaml"]
    volumes:
      - *vehicle_file
      - *credentials_file
      - ${HITCHVIEW_RECORDINGS:-./recordings}:/opt/hitchview/recordings
    environment:
      <<: *environment
      HITCHVIEW_PATH: ${HITCHVIEW_PATH:-recordings/drive.mcap}
    healthcheck:
      <<: *health_timing
      test: ["CMD", "python3", "-m", "hitchview.commands.health", "replay",
             "--router", *router_endpoint, "--vehicle", /etc/hitchview/vehicle.yaml, "--timeout", "5"]
