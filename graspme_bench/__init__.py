"""graspme-bench: a deterministic benchmark for grasp manifold estimation (GraspME)."""

__version__ = "0.1.0"
