"""The can-gateway: CAN frames in (a bus, a log, a remote bus), IMU orientations and raw frame batches out."""
