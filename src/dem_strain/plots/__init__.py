"""Figures (the only layer that imports matplotlib)."""
