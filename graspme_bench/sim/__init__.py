"""Simulation and rendering: camera geometry, the pybullet client, TinyRenderer images."""
