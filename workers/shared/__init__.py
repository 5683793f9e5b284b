"""Geometry every method shares: transforms, the hand and its guarded stop, normals, segmentation, visibility."""
