rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 12912875733
  starting_time:
    nanoseconds_since_epoch: 1797337636753548368
  message_count: 1551
  topics_with_message_count:
    - topic_metadata:
        name: /fmrl/trajectories
        type: pong_msgs/msg/TrajectoryBatch
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 100000
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: ""
      message_count: 862
    - topic_metadata:
        name: /fmrl/failures
        type: pong_msgs/msg/FailureEvent
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 100000
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: ""
      message_count: 216
    - topic_metadata:
        name: /fmrl/expert_labels
        type: pong_msgs/msg/ExpertLabels
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 100000
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: ""
      message_count: 229
    - topic_metadata:
        name: /fmrl/dataset_edits
        type: pong_msgs/msg/DatasetEdit
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 100000
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: ""
      message_count: 50
    - topic_metadata:
        name: /fmrl/counterexamples
        type: pong_msgs/msg/Counterexample
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 100000
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: ""
      message_count: 63
    - topic_metadata:
        name: /fmrl/verification_reports
        type: pong_msgs/msg/VerificationReport
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 100000
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: ""
      message_count: 6
    - topic_metadata:
        name: /fmrl/policy_weights
        type: pong_msgs/msg/PolicyWeights
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 1
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: ""
      message_count: 46
    - topic_metadata:
        name: /fmrl/pipeline_status
        type: pong_msgs/msg/PipelineStatus
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 1
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: ""
      message_count: 54
    - topic_metadata:
        name: /fmrl/dataset
        type: pong_msgs/msg/Dataset
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 1
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: ""
      message_count: 3
    - topic_metadata:
        name: /fmrl/pair_0/view
        type: visualization_msgs/msg/MarkerArray
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 1
            reliability: best_effort
            durability: volatile
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: ""
      message_count: 22
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - bag_0.mcap
  files:
    - path: bag_0.mcap
      starting_time:
        nanoseconds_since_epoch: 1797337636753548368
      duration:
        nanoseconds: 12912875733
      message_count: 1551
  custom_data: ~
  ros_distro: kilted
