"""Data in: rosbags, videos and cameras become episodes, through one preprocessing step.

    vpa.ingest.convert_spec   ConvertSpec: the TOML spec of a conversion
    vpa.ingest.preprocess     Preprocess: crop / background removal / one channel / 64×64
    vpa.ingest.ros_images     ROS image messages (raw, compressed) → uint8 arrays
    vpa.ingest.rosbag         convert_rosbag: ROS 1 / ROS 2 bags → episodes
    vpa.ingest.video          convert_video: a video file or camera → observation episodes
    vpa.ingest.convert        the shared episode writing of every converter

Importing this package imports neither torch nor rosbags; import the module you need.
"""
