cmake_minimum_required(VERSION 3.8)
project(gatgs_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/RobotSense.msg"
  "msg/RobotAction.msg"
  "msg/EpisodeStatus.msg"
  "msg/Embedding.msg"
  "msg/Negotiation.msg"
  "srv/GetFeatures.srv"
  "action/Navigate.action"
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
