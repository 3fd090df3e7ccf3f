"""Readers and writers of the on-disk formats of the field (KITTI images, calib, poses and
velodyne scans; TUM trajectories)."""
