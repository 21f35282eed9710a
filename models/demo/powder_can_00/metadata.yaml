rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 3213000000
  starting_time:
    nanoseconds_since_epoch: 1700000006425980087
  message_count: 415
  topics_with_message_count:
  - topic_metadata:
      name: /xServTopic
      type: xela_server_ros2/msg/SensStream
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 10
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
      type_description_hash: ''
    message_count: 96
  - topic_metadata:
      name: /joint_states
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 10
        reliability: reliable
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
      type_description_hash: ''
    message_count: 319
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - powder_can_00_0.mcap
  files:
  - path: powder_can_00_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000006425980087
    duration:
      nanoseconds: 3213000000
    message_count: 415
  custom_data:
    generator: tactile sim 0.1.0 (synthetic data, not a recording)
    hand_seed: '1'
    object: powder_can
    seed: '424242'
    synthetic: 'true'
    task: object
  ros_distro: ''
