"""The notebook-sized API: analyse LAMMPS dumps in one call.

>>> from dem_strain import analyze
>>> result = analyze("atoms.dump", "contacts.dump")
>>> result.frames[0].stress, result.increments[0].displacement_gradient
>>> result.deformation_gradient
"""

from __future__ import annotations

import os

from .readers import read_snapshots
from .trajectory import Trajectory, TrajectoryResult


def analyze(atoms: str | os.PathLike, contacts: str | os.PathLike, columns: str | None = None,
            method: str = "fast", walls=None, on_frame=None) -> TrajectoryResult:
    """Read a ``dump custom`` + ``dump local`` pair and analyse every frame (streamed).

    ``columns`` maps our contact column names to theirs, e.g.
    ``"id1=c_pr[1],id2=c_pr[2],fx=fnx+ftx,fy=fny+fty,dx=dx,dy=dy"``.
    """
    snaps = read_snapshots(atoms, contacts, columns=columns, walls=walls)
    return Trajectory(method=method, on_frame=on_frame).compute(snaps).result
