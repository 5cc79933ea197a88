cmake_minimum_required(VERSION 3.8)
project(pong_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/MessageId.msg"
  "msg/GameState.msg"
  "msg/StateBatch.msg"
  "msg/ActionBatch.msg"
  "msg/Trajectory.msg"
  "msg/TrajectoryBatch.msg"
  "msg/FailureEvent.msg"
  "msg/PolicyWeights.msg"
  "msg/Provenance.msg"
  "msg/ExpertLabel.msg"
  "msg/ExpertLabels.msg"
  "msg/Dataset.msg"
  "msg/DatasetEdit.msg"
  "msg/Counterexample.msg"
  "msg/VerificationReport.msg"
  "msg/PipelineStatus.msg"
  "msg/CertificationRequest.msg"
  "msg/CertificationTask.msg"
  "msg/CertifiedBox.msg"
  "msg/CertificationResult.msg"
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
