"""Which files make up a dump: one path, a glob, a folder, or a list of any of these,
put in time order by the timestep written inside each file (never by the file name).

``dump ... atoms.*.dump`` writes one file per frame; a shell lists ``atoms.1000.dump``
before ``atoms.200.dump``, and so does ``glob``. Each file's first timestep is peeked (a few
header lines; gzipped files are decompressed only that far) and the files are sorted by it.
Frames are then streamed file after file; a file whose frames do not all come after the
previous file's is refused, naming both files and timesteps.

A single path is never peeked: it may be a named pipe (``<(zcat atoms.dump.gz)``), which
can be read only once.
"""

from __future__ import annotations

import glob
import os
from typing import Callable, Iterable, Iterator, Sequence, TypeVar

from ..errors import InputError
from ._io import ByteReader
from .dump import TimeOrderError

Sources = str | os.PathLike | Sequence[str | os.PathLike]
_GLOB_CHARS = set("*?[")
# Header lines read at most to find a file's first 'ITEM: TIMESTEP' value.
_PEEK_LINES = 64

F = TypeVar("F")


def expand_sources(spec: Sources) -> list[str]:
    """Paths named by ``spec``: a path, a glob pattern (quoted on a command line, so that
    dem-strain expands it), a folder (its files, not hidden ones) or a list of these.

    An existing path is taken as is, even if its name contains glob characters. A pattern
    that matches nothing, an empty folder or an empty list is an InputError.
    """
    items = [spec] if isinstance(spec, (str, os.PathLike)) else list(spec)
    if not items:
        raise InputError("no dump file given")
    paths: list[str] = []
    for item in items:
        name = os.fspath(item)
        if os.path.isdir(name):
            found = sorted(os.path.join(name, f) for f in os.listdir(name)
                           if not f.startswith(".")
                           and os.path.isfile(os.path.join(name, f)))
            if not found:
                raise InputError("folder holds no dump files", file=name)
            paths.extend(found)
        elif not os.path.exists(name) and _GLOB_CHARS & set(name):
            found = sorted(p for p in glob.glob(name) if os.path.isfile(p))
            if not found:
                raise InputError("no file matches this pattern", file=name)
            paths.extend(found)
        else:
            paths.append(name)  # missing files are reported when opened, by the reader
    seen: dict[str, str] = {}
    for p in paths:
        key = os.path.realpath(p)
        if key in seen:
            raise InputError(f"the same file is given twice (also as {seen[key]})", file=p)
        seen[key] = p
    return paths


def first_timestep(path: str) -> int:
    """The timestep of the first frame of a dump file (InputError if there is none)."""
    with ByteReader(path) as r:
        for _ in range(_PEEK_LINES):
            line = r.readline()
            if line is None:
                break
            if line.strip() == b"ITEM: TIMESTEP":
                value = r.readline()
                try:
                    return int(value.split()[0])
                except (AttributeError, ValueError, IndexError):
                    raise InputError(f"line {r.line}: 'ITEM: TIMESTEP' is followed by "
                                     f"{value!r}, not an integer", file=path) from None
    raise InputError("no 'ITEM: TIMESTEP' in the first lines (not a LAMMPS dump?)",
                     file=path)


def time_ordered(spec: Sources, starts_of: dict[str, int] | None = None) -> list[str]:
    """:func:`expand_sources`, sorted by each file's first timestep (one file: as is).
    ``starts_of``: a dict that receives each file's first timestep, as read here (so a
    caller that pairs the files by timestep does not read each header again).

    Two files that start at the same timestep hold the same frame: an InputError."""
    paths = expand_sources(spec)
    if len(paths) == 1:
        return paths
    starts = [(first_timestep(p), k, p) for k, p in enumerate(paths)]
    if starts_of is not None:
        starts_of.update((p, t) for t, _, p in starts)
    starts.sort()
    for (t0, _, p0), (t1, _, p1) in zip(starts, starts[1:]):
        if t0 == t1:
            raise InputError(f"starts at timestep {t1}, as {p0} does: two files hold the "
                             f"same frame (a folder or pattern that mixes particle and "
                             f"contact dumps, or a frame written twice)", file=p1,
                             timestep=t1)
    return [p for _, _, p in starts]


def chained_frames(paths: Iterable[str], read: Callable[[str], Iterator[F]]) -> Iterator[F]:
    """The frames of ``read(path)`` for each path in turn (each file's own reader checks
    that its frames advance); a file whose first frame does not come after the previous
    file's last one is refused, naming both files and both timesteps."""
    last = last_path = None
    for path in paths:
        first = True
        for frame in read(path):
            t = frame.timestep
            if first and last is not None and t <= last:
                raise TimeOrderError(f"starts at timestep {t}, but {last_path} already "
                                     f"reached timestep {last} (files overlap in time)",
                                     file=path, timestep=t)
            first = False
            last, last_path = t, path
            yield frame


def describe(paths: Sequence[str]) -> str:
    """A short name for a set of files in messages: the path, or 'first ... last (N files)'."""
    if len(paths) == 1:
        return paths[0]
    return f"{paths[0]} ... {paths[-1]} ({len(paths)} files)"


__all__ = ["Sources", "expand_sources", "first_timestep", "time_ordered", "chained_frames",
           "describe"]
