cmake_minimum_required(VERSION 3.8)
project(pamplate_msgs)

find_package(ament_cmake REQUIRED)
find_package(ament_cmake_python REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ValveCommand.msg"
  "msg/Touchscreen.msg"
  "msg/PlateState.msg"
  "msg/Reference.msg"
  "msg/ControllerStatus.msg"
  "srv/PushBall.srv"
  "srv/PlaceBall.srv"
  DEPENDENCIES builtin_interfaces std_msgs
)

# The topic contract (names, types, QoS) that driver, simulator, controller and
# recorder share, so that the simulator and the driver are interchangeable.
ament_python_install_package(pamplate_topics)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
