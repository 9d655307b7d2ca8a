"""Reproductions of the paper's experiments: the disturbance study and the algorithm comparison."""
