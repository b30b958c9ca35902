"""Symbolic models (continuous systems, certificates) and the restricted expression parser."""
