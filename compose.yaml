# The HitchView stack. `deploy/docker/build-images.sh` builds the image offline first;
# `make compose-test` brings it up for real and checks it over 127.0.0.1.
# Host networking: Zenoh talks over the host's interfaces as in the tests, and a real vehicle
# needs the host network for SocketCAN anyway. Multicast scouting is off in every service;
# endpoints are explicit. Every service runs as services/services.yaml says (a test keeps the two
# equal), a client of the router (HITCHVIEW_ROUTER overrides its settings' router). The services of
# step 7 (recorder, sim, replay) join here.
name: hitchview

x-router-endpoint: &router_endpoint "${HITCHVIEW_ROUTER:-tcp/127.0.0.1:7447}"

x-hitchview: &hitchview
  image: hitchview:0.1.0
  network_mode: host
  restart: unless-stopped

# One camera agent per camera: one service folder, its camera set by HITCHVIEW_CAMERA (the services'
# list's `environment`). Without cameras (the example source is an RTSP server on this host) each
# keeps retrying and reports DEGRADED; a vehicle sets HITCHVIEW_SOURCE here.
x-camera-agent: &camera_agent
  <<: *hitchview
  entrypoint: ["python3", "services/camera-agent/main.py"]
  command: ["--settings", "services/camera-agent/settings.example.yaml"]
  depends_on:
    router:
      condition: service_healthy

services:
  router:
    <<: *hitchview
    command: ["router", "--listen", *router_endpoint]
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
    # gateway), so it runs without CAN hardware; a vehicle with SocketCAN sets HITCHVIEW_INPUT here.
    entrypoint: ["python3", "services/can-gateway/main.py"]
    command: ["--settings", "services/can-gateway/settings.example.yaml"]
    environment:
      HITCHVIEW_ROUTER: *router_endpoint
    depends_on:
      router:
        condition: service_healthy

  visual-estimator:
    <<: *hitchview
    # Reads the paired side cameras' images (camera agents, the simulator or a replay) and
    # publishes the visual articulation estimate for orientation-fusion.
    entrypoint: ["python3", "services/visual-estimator/main.py"]
    command: ["--settings", "services/visual-estimator/settings.example.yaml"]
    environment:
      HITCHVIEW_ROUTER: *router_endpoint
    depends_on:
      router:
        condition: service_healthy

  orientation-fusion:
    <<: *hitchview
    # Fuses the two IMUs (can-gateway) and the visual estimate (visual-estimator) into
    # orientation/fused and tf for the bev-renderer.
    entrypoint: ["python3", "services/orientation-fusion/main.py"]
    command: ["--settings", "services/orientation-fusion/settings.example.yaml"]
    environment:
      HITCHVIEW_ROUTER: *router_endpoint
    depends_on:
      router:
        condition: service_healthy

  sim:
    <<: *hitchview
    # The simulated vehicle in real time: camera images, the IMUs' raw frames on the remote bus can0
    # (the can-gateway decodes them) and the ground truth. Leave it out on a real vehicle.
    entrypoint: ["python3", "services/sim/main.py"]
    command: ["--settings", "services/sim/settings.example.yaml"]
    environment:
      HITCHVIEW_ROUTER: *router_endpoint
    depends_on:
      router:
        condition: service_healthy

  bev-renderer:
    <<: *hitchview
    # Renders the BEV from every camera's images (camera agents, the simulator or a replay) and the
    # fused orientation (orientation-fusion; flat until it comes).
    entrypoint: ["python3", "services/bev-renderer/main.py"]
    command: ["--settings", "services/bev-renderer/settings.example.yaml"]
    environment:
      HITCHVIEW_ROUTER: *router_endpoint
    depends_on:
      router:
        condition: service_healthy

  recorder:
    <<: *hitchview
    # Everything of the vehicle into recordings/ (a volume keeps it beyond the container).
    entrypoint: ["python3", "services/recorder/main.py"]
    command: ["--settings", "services/recorder/settings.example.yaml"]
    volumes:
      - ./recordings:/opt/hitchview/recordings
    environment:
      HITCHVIEW_ROUTER: *router_endpoint
    depends_on:
      router:
        condition: service_healthy

  camera-agent-cam1:
    <<: *camera_agent
    environment:
      HITCHVIEW_ROUTER: *router_endpoint
      HITCHVIEW_CAMERA: cam1

  camera-agent-cam2:
    <<: *camera_agent
    environment:
      HITCHVIEW_ROUTER: *router_endpoint
      HITCHVIEW_CAMERA: cam2

  camera-agent-cam3:
    <<: *camera_agent
    environment:
      HITCHVIEW_ROUTER: *router_endpoint
      HITCHVIEW_CAMERA: cam3

  camera-agent-cam4:
    <<: *camera_agent
    environment:
      HITCHVIEW_ROUTER: *router_endpoint
      HITCHVIEW_CAMERA: cam4

  camera-agent-cam5:
    <<: *camera_agent
    environment:
      HITCHVIEW_ROUTER: *router_endpoint
      HITCHVIEW_CAMERA: cam5

  camera-agent-cam6:
    <<: *camera_agent
    environment:
      HITCHVIEW_ROUTER: *router_endpoint
      HITCHVIEW_CAMERA: cam6

  replay:
    <<: *hitchview
    # Only on demand (`docker compose --profile replay up`, HITCHVIEW_PATH=recordings/FILE.mcap):
    # a replay beside the sim would publish two drives on the same keys.
    profiles: ["replay"]
    restart: "no"
    entrypoint: ["python3", "services/replay/main.py"]
    command: ["--settings", "services/replay/settings.example.yaml"]
    volumes:
      - ./recordings:/opt/hitchview/recordings
    environment:
      HITCHVIEW_ROUTER: *router_endpoint
      HITCHVIEW_PATH: ${HITCHVIEW_PATH:-recordings/drive.mcap}
    depends_on:
      router:
        condition: service_healthy
