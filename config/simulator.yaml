# Simulator node parameters (pamplate_sim simulator). Plant physics: config/plant.yaml.
simulator:
  ros__parameters: {}
