"""Projections and imports: image preprocessing, rosbag/video conversion, the dataset index
(transition tables + frame cache), torch loaders and the LeRobot export.

    vpa.data.preprocess   Preprocess: crop / background removal / one channel / resize to 64×64
    vpa.data.spec         ConvertSpec: the TOML spec of a conversion
    vpa.data.rosbag       convert_rosbag: ROS1 / ROS2 bags → episodes
    vpa.data.video        convert_video: a video file or camera → observation episodes
    vpa.data.index        DatasetIndex: DATASET/index/ (parquet tables + frame cache), read side
    vpa.data.build        build_index: `vpa build`, incremental and atomic, write side
    vpa.data.loaders      torch datasets and a batch loader over the index (imports torch)
    vpa.data.lerobot      export_lerobot: the LeRobot v3 layout

Importing this package imports neither torch nor rosbags; import the module you need.
"""
