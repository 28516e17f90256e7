"""Benchmarks: time and memory of the analysis path, against pandas, OVITO and the reference."""

# the report's sections, in run order (here, so the CLI can list them without importing
# the runner)
SECTIONS = ("scale", "files", "ovito", "reference", "streaming", "lammps", "parallel")

__all__ = ["SECTIONS"]
