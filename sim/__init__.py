"""Simulation: the pybullet peg-and-ring scene, the worker loop, episodes, evaluation, reports."""
