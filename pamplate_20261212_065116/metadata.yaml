rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    pamplate.experiment: "recorded_by: pamplate_bringup recorder (started on its own)\n\
      started: '2026-12-12T06:51:16+00:00'\nnote: 'no experiment_config given: node
      parameters and git revision unknown'\n"
  duration:
    nanoseconds: 0
  files:
  - duration:
      nanoseconds: 0
    message_count: 0
    path: pamplate_20261212_065116.mcap
    starting_time:
      nanoseconds_since_epoch: 9223372036854775807
  message_count: 0
  relative_file_paths:
  - pamplate_20261212_065116.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 9223372036854775807
  storage_identifier: mcap
  topics_with_message_count: []
  version: 9
