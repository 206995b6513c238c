"""Data in: rosbags, videos, cameras and LeRobot datasets become episodes, through one
preprocessing step.

    vpa.ingest.convert_spec   ConvertSpec: the TOML spec of a conversion
    vpa.ingest.preprocess     Preprocess: crop / background removal / one channel / 64×64
    vpa.ingest.msgtypes       message type names in every spelling; image and action types
    vpa.ingest.ros_images     ROS / Foxglove image messages (raw, compressed, depth) → uint8
    vpa.ingest.mcap_source    MCAP files of protobuf / JSON channels (Foxglove), read with mcap
    vpa.ingest.rosbag         convert_rosbag: ROS 1 / ROS 2 bags, Foxglove MCAP → episodes
    vpa.ingest.video          convert_video: a video file or camera → observation episodes
    vpa.ingest.lerobot        convert_lerobot: a local LeRobot v3 dataset → episodes
    vpa.ingest.convert        the shared episode writing of every converter

Importing this package imports neither torch nor rosbags; import the module you need.
"""
