"""Checked IR -> FitProblem: JAX distance kernels, surface sampling, CAD (lazy build123d)."""
