"""CAN input: J1939 identifiers, the IMU orientation decoder (VDS/VDS2) and python-can sources."""
