"""Where each frame of a dump begins, so that workers read only their own frames.

An uncompressed dump on disk is *indexed* once: the byte offset, line number, timestep and
row count of every frame, from the frame headers (data rows never hold ``ITEM:``, so the
next frame is the next line that starts with it). A worker then opens the file at its
first frame (:class:`FrameStart`) and parses only its frames, with the usual reader and
the usual line numbers in its error messages.

A gzipped dump or a pipe cannot be entered in the middle: :func:`split_frames` reads it
once, frame by frame (headers checked, rows not parsed), and hands each frame's bytes out.
"""

from __future__ import annotations

import os
import stat
from dataclasses import dataclass
from typing import Iterator

from ..errors import InputError
from ._io import GZIP_MAGIC, ByteReader, FrameStart
from .dump import read_header

# a frame header (TIMESTEP, NUMBER OF, BOX BOUNDS, ATOMS lines) fits in this many bytes
_HEADER_WINDOW = 1 << 16
_SCAN_BLOCK = 1 << 20


@dataclass(frozen=True)
class FrameEntry:
    """One frame of a dump: its timestep, its header's row count, and where it starts."""

    timestep: int
    count: int
    start: FrameStart


def indexable(path: str | os.PathLike) -> bool:
    """True for an uncompressed regular file (one that can be entered at a byte offset)."""
    try:
        with open(os.fspath(path), "rb") as fh:
            if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
                return False
            return fh.read(2) != GZIP_MAGIC
    except OSError:
        return False  # the reader words the error (not found, a directory, ...)


def index_frames(path: str | os.PathLike, kind: str) -> list[FrameEntry]:
    """Every frame of an uncompressed dump: offset, line, timestep, row count.

    ``kind`` is ``"ATOMS"`` (dump custom) or ``"ENTRIES"`` (dump local). Only the headers
    are read (the rows are only searched for the next header); a malformed header raises the
    reader's InputError, malformed rows are found by the worker that parses them.
    """
    return list(iter_frame_index(path, kind))


def iter_frame_index(path: str | os.PathLike, kind: str) -> Iterator[FrameEntry]:
    """:func:`index_frames` one frame at a time, so that work on the first frames can start
    while the rest of the file is indexed. An empty file raises at the first ``next``."""
    name = os.fspath(path)
    if not indexable(name):
        raise InputError("cannot index a gzipped file or a pipe (read it with "
                         "split_frames)", file=name)
    with open(name, "rb") as fh:
        fd = fh.fileno()
        size = os.fstat(fd).st_size
        offset, line, frame = 0, 0, 0
        while offset < size:
            start = FrameStart(frame=frame, line=line, offset=offset)
            window = FrameStart(frame=frame, line=line,
                                data=os.pread(fd, _HEADER_WINDOW, offset))
            with ByteReader(name, window) as r:
                h = read_header(r, kind, frame)
                if h is None:  # only blank lines left
                    break
                end = offset + r.tell()
            yield FrameEntry(h.timestep, h.count, start)
            if h.count == 0:
                nxt = end
            else:
                nxt = _next_item_line(fd, end, size)
                if nxt < 0:
                    break
            line = h.first_line - 1 + h.count
            offset = nxt
            frame += 1
    if frame == 0:
        raise InputError("file is empty (no dump frames)", file=name)


def _next_item_line(fd: int, pos: int, size: int) -> int:
    """Offset of the next line starting with ``ITEM:`` at or after ``pos`` > 0, or -1.

    Read in blocks (a mapped file would count every page in this process's memory) and
    searched for by the marker's first letter (memchr speed: numeric rows hold no capital
    I but in the odd 'INF'), then checked; a search for the whole marker runs at ~0.1 GB/s,
    since the newline it starts with is on every row."""
    block = bytearray(_SCAN_BLOCK + 5)  # reused: no fresh pages to fault in per block
    while pos < size:
        # the byte before the block (is it a newline?) and the marker's tail after it
        got = os.preadv(fd, [block], pos - 1)
        i = 1
        while True:
            i = block.find(b"I", i, min(got, _SCAN_BLOCK + 1))
            if i < 0:
                break
            if block[i - 1] == 10 and block.startswith(b"ITEM:", i) and i + 5 <= got:
                return pos - 1 + i
            i += 1
        pos += _SCAN_BLOCK
    return -1


class _RecordingReader(ByteReader):
    """A ByteReader that keeps the header lines it serves (to hand the frame on as bytes)."""

    def __init__(self, path):
        super().__init__(path)
        self.record: list[bytes] = []

    def readline(self) -> bytes | None:
        line = super().readline()
        if line is not None:
            self.record.append(line)
        return line


def split_frames(path: str | os.PathLike, kind: str) -> Iterator[tuple[int, FrameStart]]:
    """Read a dump once (gzipped, piped or plain) and yield ``(timestep, FrameStart)`` per
    frame, the FrameStart holding that frame's bytes. Headers are checked here (the
    reader's errors); rows are parsed by whoever gets the bytes."""
    what = "atoms" if kind == "ATOMS" else "entries"
    with _RecordingReader(path) as r:
        frame = 0
        while True:
            line = r.line
            r.record = []
            h = read_header(r, kind, frame)
            if h is None:
                if frame == 0:
                    raise InputError("file is empty (no dump frames)", file=r.path)
                return
            block, got = r.read_lines(h.count)
            if got < h.count:
                raise InputError(f"truncated frame: header says {h.count} {what}, file ends "
                                 f"after {got}", file=r.path, frame=frame, timestep=h.timestep)
            head = b"\n".join(r.record) + b"\n"
            r.record = []
            yield h.timestep, FrameStart(frame=frame, line=line, data=head + block)  # bytes
            del block
            frame += 1


__all__ = ["FrameEntry", "indexable", "index_frames", "iter_frame_index", "split_frames"]
