# Reference node parameters (pamplate_control reference).
reference:
  ros__parameters: {}
