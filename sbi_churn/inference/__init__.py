"""Inference: ArviZ conversion, convergence diagnostics and saved fitted models."""
