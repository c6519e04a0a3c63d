"""Grasp evaluation: grasps sampled from predicted manifolds, tried on the rebuilt scenes."""
