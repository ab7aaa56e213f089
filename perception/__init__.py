"""Perception: RGB-D point clouds, plane and cluster segmentation, colors, grasp points, tracking."""
