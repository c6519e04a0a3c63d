"""Object types: definitions (catalog), procedural meshes, and sampled instances."""
