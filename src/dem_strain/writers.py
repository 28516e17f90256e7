"""Write snapshots as LAMMPS ``dump custom`` / ``dump local`` text, full precision.

The inverse of :mod:`dem_strain.readers` for our own column set (used to export synthetic
scenes and by the tests): atoms ``id type x y radius ix iy``, contacts
``id1 id2 fx fy dx dy``.
"""

from __future__ import annotations

import gzip
import os
from typing import Iterable

import numpy as np

from .snapshot import Snapshot


def _box_lines(snap: Snapshot) -> str:
    c = snap.cell
    xlo, ylo = c.origin
    xhi, yhi = xlo + c.lx, ylo + c.ly
    bc = "pp" if c.periodic else "ff"
    if c.xy != 0.0:
        xy = c.xy
        lo_b = xlo + min(0.0, xy)
        hi_b = xhi + max(0.0, xy)
        return (f"ITEM: BOX BOUNDS xy xz yz {bc} {bc} pp\n{lo_b:.17g} {hi_b:.17g} {xy:.17g}\n"
                f"{ylo:.17g} {yhi:.17g} 0\n-0.5 0.5 0\n")
    return (f"ITEM: BOX BOUNDS {bc} {bc} pp\n{xlo:.17g} {xhi:.17g}\n{ylo:.17g} {yhi:.17g}\n"
            "-0.5 0.5\n")


def _open(path: str | os.PathLike):
    path = os.fspath(path)
    return gzip.open(path, "wt") if path.endswith(".gz") else open(path, "w")


def _rows(columns: list[np.ndarray], formats: list[str]) -> str:
    if not len(columns[0]):
        return ""
    fmt = " ".join(formats)
    return "".join(fmt % tuple(row) + "\n" for row in zip(*columns))


def write_dump_custom(path: str | os.PathLike, snapshots: Iterable[Snapshot]) -> None:
    """Atoms of each snapshot as LAMMPS ``dump custom``: id type x y radius ix iy."""
    with _open(path) as fh:
        for s in snapshots:
            radii = s.radii if s.radii is not None else np.full(s.n_particles, 0.5)
            image = s.image if s.image is not None else np.zeros((s.n_particles, 2), np.int64)
            fh.write(f"ITEM: TIMESTEP\n{int(s.timestep)}\nITEM: NUMBER OF ATOMS\n"
                     f"{s.n_particles}\n")
            fh.write(_box_lines(s))
            fh.write("ITEM: ATOMS id type x y radius ix iy\n")
            fh.write(_rows([s.ids, np.ones(s.n_particles, np.int64), s.positions[:, 0],
                            s.positions[:, 1], radii, image[:, 0], image[:, 1]],
                           ["%d", "%d", "%.17g", "%.17g", "%.17g", "%d", "%d"]))


def write_dump_local(path: str | os.PathLike, snapshots: Iterable[Snapshot]) -> None:
    """Contacts of each snapshot as LAMMPS ``dump local``: id1 id2 fx fy dx dy."""
    with _open(path) as fh:
        for s in snapshots:
            c = s.contacts
            branch = -s.contact_vectors()
            fh.write(f"ITEM: TIMESTEP\n{int(s.timestep)}\nITEM: NUMBER OF ENTRIES\n{len(c)}\n")
            fh.write(_box_lines(s))
            fh.write("ITEM: ENTRIES id1 id2 fx fy dx dy\n")
            fh.write(_rows([c.id1, c.id2, c.force[:, 0], c.force[:, 1], branch[:, 0],
                            branch[:, 1]], ["%d", "%d", "%.17g", "%.17g", "%.17g", "%.17g"]))
