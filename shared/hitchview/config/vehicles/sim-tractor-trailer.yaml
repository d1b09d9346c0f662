# The simulated tractor-trailer of the seed thesis, appendix A.1, converted to FLU
# (x forward, y left, z up): a seed vector (x_s, y_s, z_s) becomes (y_s, -x_s, z_s).
# Cameras: the seed's Rc = Rz(psi) Rx(-90) Rx(-25) is yaw psi with a 25 degree downward pitch.
# Intrinsics: Unity pinhole, 150 x 150 degree field of view at 480 x 480 px, no distortion.
schema_version: 1
name: sim-tractor-trailer

bodies:
  # Outlines for the BEV overlay (chosen to enclose the cameras; the seed gives no body size).
  tractor:
    footprint: {x_min_m: -2.4, x_max_m: 2.2, y_min_m: -1.05, y_max_m: 1.05}
  trailer:
    footprint: {x_min_m: -2.1, x_max_m: 2.1, y_min_m: -0.75, y_max_m: 0.75}

hitch:
  position_in_tractor_m: [-2.6779, 0.0, 0.0]       # seed (0, -2.6779, 0)
  trailer_origin_in_hitch_m: [-2.3221, 0.0, 0.0]   # seed (0, -2.3221, 0)

cameras:
  - {id: cam1, body: tractor, position_m: [2.1, 0.0, 0.563], yaw_deg: 0.0, pitch_down_deg: 25.0,
     model: pinhole, width: 480, height: 480, K: [[64.3078, 0, 240], [0, 64.3078, 240], [0, 0, 1]], D: []}
  - {id: cam2, body: tractor, position_m: [0.0, -1.0, 0.533], yaw_deg: -90.0, pitch_down_deg: 25.0,
     model: pinhole, width: 480, height: 480, K: [[64.3078, 0, 240], [0, 64.3078, 240], [0, 0, 1]], D: []}
  - {id: cam3, body: trailer, position_m: [0.0, -0.6979, 0.53], yaw_deg: -90.0, pitch_down_deg: 25.0,
     model: pinhole, width: 480, height: 480, K: [[64.3078, 0, 240], [0, 64.3078, 240], [0, 0, 1]], D: []}
  - {id: cam4, body: trailer, position_m: [-2.0369, 0.0, 0.53], yaw_deg: 180.0, pitch_down_deg: 25.0,
     model: pinhole, width: 480, height: 480, K: [[64.3078, 0, 240], [0, 64.3078, 240], [0, 0, 1]], D: []}
  - {id: cam5, body: trailer, position_m: [0.0, 0.6979, 0.53], yaw_deg: 90.0, pitch_down_deg: 25.0,
     model: pinhole, width: 480, height: 480, K: [[64.3078, 0, 240], [0, 64.3078, 240], [0, 0, 1]], D: []}
  - {id: cam6, body: tractor, position_m: [0.0, 1.0, 0.613], yaw_deg: 90.0, pitch_down_deg: 25.0,
     model: pinhole, width: 480, height: 480, K: [[64.3078, 0, 240], [0, 64.3078, 240], [0, 0, 1]], D: []}

imus:
  # Source addresses are this project's choice (the seed does not give them).
  - {body: tractor, source_address: 0x80, mounting_rpy_deg: [0.0, 0.0, 0.0]}
  - {body: trailer, source_address: 0x81, mounting_rpy_deg: [0.0, 0.0, 0.0]}

visual_pairs:
  # The seed's eq. 3.13: right side cameras 2 and 3, left side cameras 6 and 5.
  - {name: right, tractor_camera: cam2, trailer_camera: cam3}
  - {name: left, tractor_camera: cam6, trailer_camera: cam5}

bev:
  forward_m: [-15.0, 10.0]
  left_m: [-12.5, 12.5]
  m_per_px: 0.025
