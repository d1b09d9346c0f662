"""The camera-agent: one camera's stream, device, file or folder in, its JPEG images, calibration
and mounting out (run once per camera)."""
