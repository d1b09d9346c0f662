# The stack's services, one entry each: compose.yaml and the launcher run exactly these commands
# (tests/services/test_service_list.py keeps compose.yaml equal to this list). Paths are relative to
# the project root, the folder above services/ (in the image: /opt/hitchview, its working directory).
# Loaded by hitchview.service.load_service_list.
services:
  - name: can-gateway
    main: services/can-gateway/main.py
    settings: services/can-gateway/settings.example.yaml
  - name: visual-estimator
    main: services/visual-estimator/main.py
    settings: services/visual-estimator/settings.example.yaml
  - name: sim
    main: services/sim/main.py
    settings: services/sim/settings.example.yaml
  - name: recorder
    main: services/recorder/main.py
    settings: services/recorder/settings.example.yaml
  - name: replay
    main: services/replay/main.py
    settings: services/replay/settings.example.yaml
