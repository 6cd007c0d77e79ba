"""The ROS readers: ROS 1 bags and rosbag2 (``rosbag``), plain MCAP files (``mcap``).

Two entry points (``rosbag = emgpost_ros.rosbag``, ``mcap = emgpost_ros.mcap``)
share :mod:`emgpost_ros.recording` (ROS message semantics: topics, stamps, poses,
σ and EMG streams) and :mod:`emgpost_ros.msglayout` (the numpy fast path for
fixed-layout messages). A rosbag2 folder in MCAP storage is read through the
MCAP source, and an MCAP file may name a bag as its MVC recording, so the two
live in one package.
"""
