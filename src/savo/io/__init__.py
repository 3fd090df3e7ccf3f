"""Readers and writers of the on-disk formats of the field (KITTI, TUM)."""
