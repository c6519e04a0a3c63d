"""Other tools' prediction files into graspme-bench predictions (what `score` takes)."""
