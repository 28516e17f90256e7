"""Benchmarks: time and memory of the analysis path, against pandas, OVITO and the reference."""
