# The HitchView stack. `deploy/docker/build-images.sh` builds the image offline first.
# Host networking: Zenoh talks over the host's interfaces as in the tests, and a real vehicle
# needs the host network for SocketCAN anyway. Multicast scouting is off in every service;
# endpoints are explicit. The services of step 6 (can-gateway, camera agents, orientation-fusion,
# visual-estimator, bev-renderer, recorder) join here, each a client of the router.
name: hitchview

x-hitchview: &hitchview
  image: hitchview:0.1.0
  network_mode: host
  restart: unless-stopped

services:
  router:
    <<: *hitchview
    command: ["router", "--listen", "${HITCHVIEW_ROUTER:-tcp/127.0.0.1:7447}"]
