# Hardware driver parameters (pamplate_driver driver): serial port and calibration.
driver:
  ros__parameters: {}
