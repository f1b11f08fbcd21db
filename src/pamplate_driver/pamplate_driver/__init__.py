"""pamplate driver: serial protocol, Arduino bridge node and calibration."""
