# The stack's services, one entry each: compose.yaml and the launcher run exactly these commands
# (tests/services/test_service_list.py keeps compose.yaml equal to this list). Paths are relative to
# the project root, the folder above services/ (in the image: /opt/hitchview, its working directory).
# Loaded by hitchview.service.load_service_list. Several entries may run one service folder
# (`service`), each with the HITCHVIEW_<FIELD> variables that set it apart (`environment`).
# `profiles`: where it runs (vehicle, sim, replay; default all), compose's profiles and the
# launcher's modes: the camera agents on a vehicle, the simulator in its place, a replay instead of both.
# `publishes`: the keys (under hitchview/<vehicle>/) the entry may put on besides its own health/,
# log/ and alive/ ones; with access control on, the router lets it put on nothing else
# (hitchview.transport.security, deploy/security/README.md).
services:
  - name: can-gateway
    main: services/can-gateway/main.py
    settings: services/can-gateway/settings.example.yaml
    publishes: [imu/**, can/**]
  - name: visual-estimator
    main: services/visual-estimator/main.py
    settings: services/visual-estimator/settings.example.yaml
    publishes: [articulation/**]
  - name: orientation-fusion
    main: services/orientation-fusion/main.py
    settings: services/orientation-fusion/settings.example.yaml
    publishes: [orientation/**, tf]
  - name: camera-agent-cam1
    service: camera-agent
    main: services/camera-agent/main.py
    settings: services/camera-agent/settings.example.yaml
    publishes: [camera/cam1/**, tf]
    environment: {HITCHVIEW_CAMERA: cam1}
    profiles: [vehicle]
  - name: camera-agent-cam2
    service: camera-agent
    main: services/camera-agent/main.py
    settings: services/camera-agent/settings.example.yaml
    publishes: [camera/cam2/**, tf]
    environment: {HITCHVIEW_CAMERA: cam2}
    profiles: [vehicle]
  - name: camera-agent-cam3
    service: camera-agent
    main: services/camera-agent/main.py
    settings: services/camera-agent/settings.example.yaml
    publishes: [camera/cam3/**, tf]
    environment: {HITCHVIEW_CAMERA: cam3}
    profiles: [vehicle]
  - name: camera-agent-cam4
    service: camera-agent
    main: services/camera-agent/main.py
    settings: services/camera-agent/settings.example.yaml
    publishes: [camera/cam4/**, tf]
    environment: {HITCHVIEW_CAMERA: cam4}
    profiles: [vehicle]
  - name: camera-agent-cam5
    service: camera-agent
    main: services/camera-agent/main.py
    settings: services/camera-agent/settings.example.yaml
    publishes: [camera/cam5/**, tf]
    environment: {HITCHVIEW_CAMERA: cam5}
    profiles: [vehicle]
  - name: camera-agent-cam6
    service: camera-agent
    main: services/camera-agent/main.py
    settings: services/camera-agent/settings.example.yaml
    publishes: [camera/cam6/**, tf]
    environment: {HITCHVIEW_CAMERA: cam6}
    profiles: [vehicle]
  - name: bev-renderer
    main: services/bev-renderer/main.py
    settings: services/bev-renderer/settings.example.yaml
    publishes: [bev/**]
  - name: sim
    main: services/sim/main.py
    settings: services/sim/settings.example.yaml
    publishes: [camera/**, can/**, tf, truth/**]
    profiles: [sim]
  - name: recorder
    main: services/recorder/main.py
    settings: services/recorder/settings.example.yaml
    publishes: []
  - name: replay
    main: services/replay/main.py
    settings: services/replay/settings.example.yaml
    publishes: [camera/**, can/**, truth/**]
    profiles: [replay]
