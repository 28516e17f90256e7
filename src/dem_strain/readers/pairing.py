"""Snapshots from a ``dump custom`` (particles) and a ``dump local`` (contacts), paired by
timestep while streaming both files together.

Each side may be one file, a glob, a folder or a list of files (one file per frame, as
``dump ... atoms.*.dump`` writes); the files are put in time order by the timesteps inside
them (:mod:`dem_strain.readers.sources`)."""

from __future__ import annotations

import os
import warnings
from typing import Callable, Iterator, Mapping

import numpy as np

from ..errors import DemStrainWarning, InputError
from ..snapshot import Snapshot, WallBox, WallContacts
from ._io import FrameStart
from .columns import ColumnMap
from .dump import AtomsFrame, LocalFrame, TimeOrderError, read_dump_custom, read_dump_local
from .sources import Sources, chained_frames, describe, time_ordered
from .touching import drop_non_touching, message as non_touching_message
from .walls import FLAG, WallFixes, box_walls, column, wall_fix_columns

# The two dumps print the same box; beyond this relative difference they are not one run.
_CELL_RTOL = 1e-9

Walls = WallBox | str | Mapping | WallFixes | Callable[[AtomsFrame], WallBox] | None


TIMESTEPS = ("paired", "common")


def paired(atoms: Iterator, local: Iterator, timestep: Callable, common: bool,
           mismatch: Callable, skipped: Callable | None = None) -> Iterator[tuple]:
    """The frames of two time-ordered streams, paired by timestep: (a, c) in order. Paired
    (``common`` False): a timestep in one stream only raises ``mismatch(a, c, k)`` (``k``:
    the number of the pair, None for a stream that has ended). Common: a frame whose timestep
    the other stream lacks is skipped, ``skipped(side, frame)`` told of it (side 0: the
    first stream), and so is the first frame left when one stream ends before the other
    (the rest are not read). The one rule of every reader of paired dumps (read_snapshots
    and the parallel plans), so that they skip the same frames."""
    k = 0
    a, c = next(atoms, None), next(local, None)
    while a is not None or c is not None:
        if a is not None and c is not None and timestep(a) == timestep(c):
            yield a, c
            k += 1
            a, c = next(atoms, None), next(local, None)
            continue
        if not common:
            raise mismatch(a, c, k)
        side = 0 if c is None or (a is not None and timestep(a) < timestep(c)) else 1
        if skipped is not None:
            skipped(side, a if side == 0 else c)
        if a is None or c is None:
            return  # one has ended: nothing left to pair
        if side == 0:
            a = next(atoms, None)
        else:
            c = next(local, None)


def skip_warner(a_name: str, c_name: str, timestep: Callable) -> Callable:
    """The ``skipped`` of :func:`paired` for two dumps (``timestep``: of a frame, as given
    to paired): one warning, at the first frame skipped (every later one is skipped the same
    way)."""
    said = []

    def skipped(side: int, frame) -> None:
        if said:
            return
        said.append(True)
        t = timestep(frame)
        has, lacks = (a_name, c_name) if side == 0 else (c_name, a_name)
        warnings.warn(f"{has}, timestep {t}: not in {lacks}: skipped, as is every timestep "
                      f"only one of the dumps holds (common timesteps)", DemStrainWarning,
                      stacklevel=4)
    return skipped


def read_snapshots(atoms_path: Sources, contacts_path: Sources,
                   columns: ColumnMap | str | Mapping | None = None,
                   walls: Walls = None, non_touching: str = "drop", *,
                   start: tuple[FrameStart, FrameStart] | None = None,
                   index: int | None = None, timesteps: str = "paired") -> Iterator[Snapshot]:
    """Iterate over validated Snapshots, pairing the two dumps' frames by timestep.

    ``columns``: a :class:`ColumnMap` (or its spec string / mapping) for the dump local.
    ``walls``: None (the cell is the assembly, or a free assembly in a non-periodic box);
    the wall fixes, ``"xlo=ID,xhi=ID,ylo=ID,yhi=ID"`` (or that mapping, or a
    :class:`~dem_strain.readers.walls.WallFixes`): walls and wall contacts from the fixes'
    per-atom ``contacts`` columns ``f_ID[1..8]`` of the atoms dump, every wall located in
    every frame from its own contact points; ``"box"``: walls on the faces of the dump's
    non-periodic box, contacts from whatever wall-fix columns the dump holds (refused when
    those do not lie on the faces); a :class:`WallBox`; or a callable ``AtomsFrame ->
    WallBox`` or ``-> (WallBox, WallContacts)``. ``atoms_path``, ``contacts_path``: a file,
    a glob pattern, a folder or a list of these (sorted by the timesteps inside, not by
    name). ``non_touching``: contact rows of pairs that do not touch (zero force, centre
    distance > r1 + r2; a dump written without ``cutoff radius``) are dropped with one
    :class:`DemStrainWarning` (``"drop"``), kept (``"keep"``) or refused (``"error"``). A
    timestep in one file but not the other raises InputError naming both files and the
    timestep; so do frames that do not advance in time. ``timesteps="common"``: only the
    timesteps both dumps hold are read (dumps written at different intervals, or a run
    stopped between writing the two), the others skipped with one warning (:func:`paired`).
    ``start``: where to begin in each file (a worker reading its own frames, see
    :func:`dem_strain.readers.index_frames`; the files are then single paths);
    ``index``: the number of the first snapshot (default: its frame number in the files).
    """
    cmap = ColumnMap.coerce(columns)
    if timesteps not in TIMESTEPS:
        raise InputError(f"timesteps must be one of {', '.join(TIMESTEPS)}, got {timesteps!r}")
    if start is None:
        a_files, c_files = time_ordered(atoms_path), time_ordered(contacts_path)
        a_name, c_name = describe(a_files), describe(c_files)
        atoms = chained_frames(a_files, read_dump_custom)
        local = chained_frames(c_files, read_dump_local)
    else:
        a_name, c_name = os.fspath(atoms_path), os.fspath(contacts_path)
        atoms = read_dump_custom(a_name, start=start[0])
        local = read_dump_local(c_name, start=start[1])
    warned = set()
    previous = None
    if index is None:
        index = start[0].frame if start is not None else 0
    first = index

    def mismatch(a, c, k):
        _time_order_first(atoms, local)
        return _mismatch(a, c, a_name, c_name, first + k)
    def timestep(frame) -> int:
        return frame.timestep
    # a worker reading its own frames (``start``) skips silently: the plan that handed them
    # out warned once already
    for a, c in paired(atoms, local, timestep, timesteps == "common", mismatch,
                       None if start is not None else skip_warner(a_name, c_name, timestep)):
        snap = _pair(a, c, cmap, walls, index, non_touching, warned,
                     like=None if previous is None else previous[2])
        # only a periodic cell's image shifts use the box: between walls nothing is lost
        if (previous is not None and snap.contacts.branch is None and snap.cell.periodic
                and "branch" not in warned
                and not np.array_equal(previous[0], snap.cell.matrix)):
            warned.add("branch")  # once per read: every later frame loses the same way
            warnings.warn(_no_branch_message(c, previous[1]), DemStrainWarning, stacklevel=2)
        # the frame before: its id table and contact rows, where they hold (validated(like=))
        previous = (snap.cell.matrix, snap.timestep, snap)
        yield snap
        index += 1


def _no_branch_message(c: LocalFrame, previous: int) -> str:
    return (f"{c.source}, timestep {c.timestep}: the box deforms (it differs from timestep "
            f"{previous}) and the contacts carry no dx dy, so branch vectors are rebuilt "
            f"from the dumped box, which fix deform has already moved past the box the "
            f"forces were computed in: the stress (8) misses LAMMPS's virial by about one "
            f"step's strain (the strain is unaffected). Add 'dx dy' to compute pair/local "
            f"(every pair style has them) and map them with --columns dx=...,dy=...")


def read_snapshot(atoms_path: Sources, contacts_path: Sources,
                  columns: ColumnMap | str | Mapping | None = None, walls: Walls = None,
                  timestep: int | None = None, non_touching: str = "drop") -> Snapshot:
    """One validated Snapshot: the first frame (in time) of each side, or the frames at
    ``timestep`` (then the files need not pair frame by frame; other frames are skipped
    unparsed). Sides and ``non_touching`` as for :func:`read_snapshots`."""
    cmap = ColumnMap.coerce(columns)
    a_files, c_files = time_ordered(atoms_path), time_ordered(contacts_path)
    a_name, c_name = describe(a_files), describe(c_files)
    wanted = None if timestep is None else {int(timestep)}
    a = next(chained_frames(a_files, lambda p: read_dump_custom(p, timesteps=wanted)), None)
    c = next(chained_frames(c_files, lambda p: read_dump_local(p, timesteps=wanted)), None)
    if timestep is None:
        if a.timestep != c.timestep:
            raise _mismatch(a, c, a_name, c_name, 0)
    else:
        for frame, name in ((a, a_name), (c, c_name)):
            if frame is None:
                raise InputError(f"no frame with timestep {timestep}", file=name)
    return _pair(a, c, cmap, walls, a.frame, non_touching, set())


def _time_order_first(*sides: Iterator) -> None:
    """A frame out of time order just after a mismatch explains it better (one swapped
    frame in one file shows first as a timestep missing from the other): raise that."""
    for side in sides:
        try:
            next(side, None)
        except TimeOrderError:
            raise
        except InputError:
            continue  # another problem further on: the mismatch is reported first


def _mismatch(a: AtomsFrame | None, c: LocalFrame | None, a_name: str, c_name: str,
              index: int) -> InputError:
    return unpaired_error(None if a is None else a.timestep,
                          None if c is None else c.timestep, a_name, c_name, index)


def unpaired_error(a_timestep: int | None, c_timestep: int | None, a_name: str, c_name: str,
                   index: int) -> InputError:
    """The error for frame ``index``: timestep ``a_timestep`` of the particle dump (None: it
    has ended) against ``c_timestep`` of the contact dump."""
    if c_timestep is None or (a_timestep is not None and a_timestep < c_timestep):
        t, has, lacks = a_timestep, a_name, c_name
    else:
        t, has, lacks = c_timestep, c_name, a_name
    return InputError(f"timestep {t} is in {has} but not in {lacks} (particle and contact "
                      f"dumps are paired by timestep; write both at the same interval, or "
                      f"analyse only the timesteps both hold: --common-timesteps)",
                      frame=index, timestep=t)


def _walls_for(a: AtomsFrame, walls: Walls) -> tuple[WallBox | None, WallContacts | None]:
    """The walls and wall contacts of an atoms frame, as ``walls`` asks (read_snapshots)."""
    if walls is None:
        return None, None
    if isinstance(walls, WallBox):
        return walls, None
    if isinstance(walls, str) and walls == "box":
        return box_walls(a)
    if isinstance(walls, (str, Mapping, WallFixes)):
        return WallFixes.coerce(walls).apply(a)
    got = walls(a)
    return (got, None) if isinstance(got, WallBox) else got


def _pair(a: AtomsFrame, c: LocalFrame, cmap: ColumnMap, walls: Walls,
          index: int, non_touching: str = "drop", warned: set | None = None,
          like: Snapshot | None = None) -> Snapshot:
    diff = np.abs(np.r_[a.cell.origin - c.cell.origin,
                        (a.cell.matrix - c.cell.matrix).ravel()])
    scale = max(a.cell.lx, a.cell.ly)
    if diff.max() > _CELL_RTOL * scale or a.cell.periodic != c.cell.periodic:
        raise InputError(f"the box differs between {a.source} and {c.source} at this "
                         f"timestep (not the same run?)", frame=index, timestep=a.timestep)
    contacts = cmap.apply(c)
    if walls is None and not a.cell.periodic and warned is not None and "walls" not in warned:
        _warn_unused_walls(a, index, warned)
    wall_box, wall_contacts = _walls_for(a, walls)
    snap = Snapshot(cell=a.cell, ids=a.ids, positions=a.positions, contacts=contacts,
                    radii=a.radii, image=a.image, walls=wall_box, wall_contacts=wall_contacts,
                    timestep=a.timestep, source=f"{a.source} + {c.source}", frame=index)
    snap, dropped = drop_non_touching(snap, non_touching)
    if dropped and warned is not None and "touching" not in warned:
        warned.add("touching")
        warnings.warn(f"{snap.source}, frame {index}, timestep {snap.timestep}: "
                      f"{non_touching_message(dropped, dropped + snap.n_contacts)}. Dropped "
                      f"here and in every later frame that has them", DemStrainWarning,
                      stacklevel=3)
    return snap.validated(like=like)


def _warn_unused_walls(a: AtomsFrame, index: int, warned: set) -> None:
    """Warn, once a read, when a bounded frame read without walls has atoms touching wall
    fixes (their contacts arrays f_ID[1..8] in the atoms dump): it is then analysed as a free
    assembly, whose stress leaves the wall forces out."""
    fixes = wall_fix_columns(a.columns)
    if not fixes:  # a dump without wall fixes' columns: nothing to look for in later frames
        warned.add("walls")
        return
    touching = sum(int(np.count_nonzero(a.columns[column(f, FLAG)])) for f in fixes)
    if not touching:
        return
    warned.add("walls")
    warnings.warn(f"{a.source}, frame {index}, timestep {a.timestep}: the dump holds the wall "
                  f"contacts of fix {', '.join(fixes)} ({touching} touching), but no walls "
                  f"were given: analysed as a free assembly, without the wall forces. Give "
                  f"the walls (--walls xlo=ID,xhi=ID,ylo=ID,yhi=ID, or --walls box) to "
                  f"include them", DemStrainWarning, stacklevel=4)


__all__ = ["read_snapshots", "read_snapshot", "unpaired_error", "paired", "TIMESTEPS"]
