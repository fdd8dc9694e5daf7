"""Core values and plumbing: uncertain values and the paper's arithmetic, errors, registries, files."""
