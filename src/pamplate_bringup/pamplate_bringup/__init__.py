"""Launcher, rosbag recorder, experiment report and batch experiments of pamplate."""
