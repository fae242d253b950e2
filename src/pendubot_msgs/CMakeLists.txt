cmake_minimum_required(VERSION 3.8)
project(pendubot_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/EffortCommand.msg"
  "msg/ControllerState.msg"
  "msg/SupervisorStatus.msg"
  "msg/TorqueEnable.msg"
  "msg/PlantStatus.msg"
  "srv/SetMode.srv"
  "srv/SetSetpoint.srv"
  "srv/ResetState.srv"
  DEPENDENCIES std_msgs builtin_interfaces
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
