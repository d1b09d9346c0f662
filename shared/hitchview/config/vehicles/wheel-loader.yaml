# The seed's Volvo L70G wheel loader, appendix A.2, converted to FLU (x forward, y left, z up):
# a seed vector (x_s, y_s, z_s) becomes (y_s, -x_s, z_s). Camera tilts alpha (Table A.2) are
# downward pitches of |alpha|; yaws keep their meaning (0 forward, -90 right, 90 left, 180 rear).
# Intrinsics: 1920x1080 fisheye (OpenCV equidistant model) from the seed's ChArUco calibration.
schema_version: 1
name: wheel-loader

bodies:
  # Outlines for the BEV overlay: approximate L70G front (with bucket) and rear frames.
  tractor:
    footprint: {x_min_m: -0.9, x_max_m: 3.2, y_min_m: -1.3, y_max_m: 1.3}
  trailer:
    footprint: {x_min_m: -2.5, x_max_m: 0.9, y_min_m: -1.3, y_max_m: 1.3}

hitch:
  position_in_tractor_m: [-1.0, 0.0, 0.0]        # seed (0, -1.0, 0)
  trailer_origin_in_hitch_m: [-0.92, 0.0, 0.0]   # seed (0, -0.92, 0)

cameras:
  - {id: cam1, body: tractor, position_m: [0.0, 0.0, 2.1], yaw_deg: 0.0, pitch_down_deg: 45.0,
     model: fisheye, width: 1920, height: 1080,
     K: [[730.0, 0.0, 1004.33506], [0.0, 730.0, 534.881456], [0, 0, 1]],
     D: [-0.03698064, 0.00851613, -0.01319105, 0.00338194]}
  - {id: cam2, body: tractor, position_m: [0.0, -1.15, 2.1], yaw_deg: -90.0, pitch_down_deg: 57.5,
     model: fisheye, width: 1920, height: 1080,
     K: [[730.0, 0.0, 1004.33506], [0.0, 730.0, 534.881456], [0, 0, 1]],
     D: [-0.03698064, 0.00851613, -0.01319105, 0.00338194]}
  - {id: cam3, body: trailer, position_m: [0.0, -1.2, 1.9], yaw_deg: -90.0, pitch_down_deg: 59.5,
     model: fisheye, width: 1920, height: 1080,
     K: [[730.0, 0.0, 1004.33506], [0.0, 730.0, 534.881456], [0, 0, 1]],
     D: [-0.03698064, 0.00851613, -0.01319105, 0.00338194]}
  - {id: cam4, body: trailer, position_m: [-2.36, 0.0, 2.05], yaw_deg: 180.0, pitch_down_deg: 56.0,
     model: fisheye, width: 1920, height: 1080,
     K: [[730.0, 0.0, 1004.33506], [0.0, 730.0, 534.881456], [0, 0, 1]],
     D: [-0.03698064, 0.00851613, -0.01319105, 0.00338194]}
  - {id: cam5, body: trailer, position_m: [0.0, 1.2, 1.9], yaw_deg: 90.0, pitch_down_deg: 55.0,
     model: fisheye, width: 1920, height: 1080,
     K: [[730.0, 0.0, 1004.33506], [0.0, 730.0, 534.881456], [0, 0, 1]],
     D: [-0.03698064, 0.00851613, -0.01319105, 0.00338194]}
  - {id: cam6, body: tractor, position_m: [0.0, 1.15, 2.1], yaw_deg: 90.0, pitch_down_deg: 45.4,
     model: fisheye, width: 1920, height: 1080,
     K: [[730.0, 0.0, 1004.33506], [0.0, 730.0, 534.881456], [0, 0, 1]],
     D: [-0.03698064, 0.00851613, -0.01319105, 0.00338194]}

imus:
  # CPAC IMUs on J1939; source addresses are this project's choice (the seed does not give them).
  - {body: tractor, source_address: 0x80, mounting_rpy_deg: [0.0, 0.0, 0.0]}
  - {body: trailer, source_address: 0x81, mounting_rpy_deg: [0.0, 0.0, 0.0]}

visual_pairs:
  - {name: right, tractor_camera: cam2, trailer_camera: cam3}
  - {name: left, tractor_camera: cam6, trailer_camera: cam5}

bev:
  forward_m: [-11.5, 8.5]
  left_m: [-10.0, 10.0]
  m_per_px: 0.02
