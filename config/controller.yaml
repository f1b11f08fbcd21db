# Controller node parameters (pamplate_control controller). Plant physics: config/plant.yaml.
controller:
  ros__parameters: {}
