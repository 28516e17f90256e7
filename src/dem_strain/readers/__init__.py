"""Readers of LAMMPS output: ``dump custom``, ``dump local`` and data files -> Snapshots.

Public API::

    read_dump_custom(path) -> Iterator[AtomsFrame]
    read_dump_local(path, columns=None) -> Iterator[LocalFrame]
    ColumnMap.parse("id1=c_pr[1],id2=c_pr[2],fx=c_pl[1]+c_pl[3],...") -> ColumnMap
    read_snapshots(atoms, contacts, columns=None, walls=None, non_touching="drop")
        -> Iterator[Snapshot]
    read_snapshot(atoms, contacts, columns=None, walls=None, timestep=None)
    sources.time_ordered(spec) -> list[str]   # files, globs, folders -> time order
        walls="xlo=ID,xhi=ID,ylo=ID,yhi=ID": wall contacts from the fixes' f_ID[1..8]
    read_data(path, periodic=True) -> DataFile;  DataFile.snapshot(contacts=None)
    index_frames(path, kind) -> [FrameEntry];  split_frames(path, kind) -> (timestep, FrameStart)

Every reader streams (one frame in memory), reads plain or gzipped files, and raises
:class:`dem_strain.errors.InputError` naming file, frame and problem on bad input. ``atoms``
and ``contacts`` may each be a file, a glob pattern, a folder or a list of files (one file
per frame), put in time order by the timesteps inside; frames that do not advance in time
are refused (:class:`TimeOrderError`).
"""

from ._io import FrameStart
from .columns import ColumnMap
from .datafile import DataFile, read_data
from .dump import AtomsFrame, LocalFrame, TimeOrderError, read_dump_custom, read_dump_local
from .index import FrameEntry, index_frames, indexable, iter_frame_index, split_frames
from .pairing import read_snapshot, read_snapshots, unpaired_error
from .walls import WallFixes

__all__ = [
    "AtomsFrame", "ColumnMap", "DataFile", "FrameEntry", "FrameStart", "LocalFrame",
    "TimeOrderError", "WallFixes", "index_frames", "indexable", "iter_frame_index", "read_data",
    "read_dump_custom", "read_dump_local", "read_snapshot", "read_snapshots", "split_frames",
    "unpaired_error",
]
