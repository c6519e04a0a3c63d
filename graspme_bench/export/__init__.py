"""Exports of generated subsets to the formats other training tools read."""
