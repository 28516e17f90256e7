"""Byte-level plumbing shared by the readers: open (plain or gzip), stream lines, parse blocks.

Header lines are few and read one at a time; data rows are read as one byte block (the N-th
newline is found with numpy) and parsed by the pandas C tokenizer, so no Python loop ever
runs per data row and only one frame is held in memory.

A frame that is the whole rest of an uncompressed file (a file per frame, as
``dump ... dump.*`` writes, or the last frame) is not copied at all: pandas parses it from
the path, which in pandas 3 is about 2.5x faster than from a buffer or file object
(measured, docs/benchmarks.md) because its path reader overlaps reading and conversion.
"""

from __future__ import annotations

import gzip
import io
import mmap
import os
import re
import zlib
from dataclasses import dataclass, field
from typing import BinaryIO

import numpy as np

from .. import kernel
from ..errors import InputError, quoted

CHUNK = 1 << 22  # 4 MiB reads: large enough to amortise, small enough to stream
# A reader's first read: a frame's header is a few hundred bytes, and a frame that is the
# rest of its file is then mapped, not read, so a first read of CHUNK was 4 MiB of fresh
# buffer (~1000 page faults) per file for nothing. Reads double from here up to CHUNK.
FIRST_CHUNK = 1 << 16
# Longest line accepted. LAMMPS writes a few hundred bytes per line at most; a file with no
# newline for megabytes is not a dump (and would be held whole in memory to find one).
MAX_LINE = 1 << 20
GZIP_MAGIC = b"\x1f\x8b"
_LEADING_WS = re.compile(rb"\s*")


def open_binary(path: str | os.PathLike) -> BinaryIO:
    """Open ``path`` for binary reading, transparently gunzipping; InputError if impossible.

    The file is opened once and its first bytes peeked, not re-read: a named pipe (``<(zcat
    f)`` in a shell) can be read only once."""
    name = os.fspath(path)
    try:
        fh = open(name, "rb")
        if fh.peek(2)[:2] == GZIP_MAGIC:
            return _GzipReader(fh)
        return fh
    except FileNotFoundError:
        raise InputError("file not found", file=name) from None
    except IsADirectoryError:
        raise InputError("is a directory, not a file", file=name) from None
    except OSError as exc:
        raise InputError(f"cannot open file ({exc.strerror or exc})", file=name) from None


def _is_stream(fh) -> bool:
    """A pipe or other non-regular file under ``fh`` (a gzip stream's file too)."""
    import stat
    raw = getattr(fh, "_file", fh)
    try:
        return not stat.S_ISREG(os.fstat(raw.fileno()).st_mode) and hasattr(fh, "read1")
    except (OSError, ValueError, AttributeError):
        return False


@dataclass(frozen=True)
class FileRows:
    """Data rows left on disk: the rest of an uncompressed file from byte ``offset`` (after
    ``skip`` lines), where the header promised ``count`` rows; ``first`` is its first row."""

    path: str
    offset: int
    skip: int
    count: int
    first: bytes

    def read(self) -> bytes:
        """The rows as bytes (for the general parser and its error messages)."""
        with open(self.path, "rb") as fh:
            fh.seek(self.offset)
            return fh.read()


@dataclass(frozen=True)
class FrameStart:
    """Where a reader starts inside a dump, for a worker that reads only its own frames.

    Frame number ``frame`` of the file begins after ``line`` lines, at byte ``offset`` of
    the (uncompressed, seekable) file; or, with ``data``, it is the first frame of bytes
    read by someone else (a gzipped or piped dump is read once and its frames handed out).
    """

    frame: int = 0
    line: int = 0
    offset: int = 0
    data: bytes | None = field(default=None, repr=False)


class _GzipReader(gzip.GzipFile):
    """A gzip stream over an open file that closes the file with itself."""

    def __init__(self, fh: BinaryIO):
        super().__init__(fileobj=fh, mode="rb")
        self._file = fh

    def close(self) -> None:
        try:
            super().close()
        finally:
            self._file.close()


class ByteReader:
    """A buffered line reader over a (possibly gzipped) file that counts lines.

    ``readline`` serves header lines; ``read_lines(n)`` returns the next ``n`` lines as one
    bytes block without splitting them in Python. ``start`` begins the reader at a frame
    in the middle of the file (or on bytes handed over; ``path`` then only names them).
    """

    def __init__(self, path: str | os.PathLike, start: FrameStart | None = None):
        self.path = os.fspath(path)
        if start is not None and start.data is not None:
            self._raw = io.BytesIO(start.data)
            self._plain = False
        else:
            self._raw = open_binary(path)
            self._plain = not isinstance(self._raw, gzip.GzipFile)
            if start is not None and start.offset:
                if not self._plain:
                    self._raw.close()
                    raise InputError("cannot start in the middle of a gzipped file",
                                     file=self.path)
                self._raw.seek(start.offset)
        # a pipe (a FIFO, <(zcat f)): take what has arrived, do not wait for a full chunk,
        # so that frames already written are analysed while the writer goes on
        self._stream = _is_stream(self._raw)
        self._buf = b""
        self._pos = 0
        self._eof = False
        self._chunk = min(FIRST_CHUNK, CHUNK)
        # lines consumed so far (1-based number of the last line read)
        self.line = start.line if start is not None else 0

    def tell(self) -> int:
        """Byte position of the next unread byte (in the decompressed stream)."""
        return self._raw.tell() - (len(self._buf) - self._pos)

    def close(self) -> None:
        self._raw.close()

    def __enter__(self) -> "ByteReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _read_chunk(self) -> bytes:
        try:
            size, self._chunk = self._chunk, min(CHUNK, 2 * self._chunk)
            chunk = self._raw.read1(size) if self._stream else self._raw.read(size)
        except (OSError, EOFError, zlib.error) as exc:
            # gzip raises BadGzipFile (an OSError) or EOFError on a corrupt/truncated stream
            raise InputError(f"cannot read file: {exc} (corrupt or truncated?)",
                             file=self.path) from None
        if not chunk:
            self._eof = True
        return chunk

    def readline(self) -> bytes | None:
        """Next line without its newline, or None at end of file."""
        while True:
            i = self._buf.find(b"\n", self._pos)
            if i >= 0:
                line = self._buf[self._pos:i]
                self._pos = i + 1
                self.line += 1
                return line
            if self._eof:
                if self._pos < len(self._buf):
                    line = self._buf[self._pos:]
                    self._pos = len(self._buf)
                    self.line += 1
                    return line
                return None
            if len(self._buf) - self._pos > MAX_LINE:
                self._too_long(self.line + 1)
            chunk = self._read_chunk()
            self._buf = self._buf[self._pos:] + chunk
            self._pos = 0

    def _too_long(self, line: int):
        raise InputError(f"line {line} is longer than {MAX_LINE} bytes without a newline "
                         "(not a LAMMPS dump or data file?)", file=self.path)

    def rest_if_last(self, n: int, marker: bytes = b"ITEM:",
                     max_skip: int = 100) -> FileRows | None:
        """If the rest of an uncompressed file holds no ``marker`` (no further frame) and at
        most ``max_skip`` lines come before it (pandas skips lines slowly), consume it and
        return it as :class:`FileRows` of ``n`` expected rows (the parser checks the count);
        otherwise consume nothing and return None."""
        if not self._plain or self.line > max_skip or n < 1:
            return None
        raw = self._raw
        try:
            offset = raw.tell() - (len(self._buf) - self._pos)
            size = os.fstat(raw.fileno()).st_size
            if size <= offset:
                return None
            # searched backwards in the mapped file: no copy; a later frame is found at once
            with mmap.mmap(raw.fileno(), 0, access=mmap.ACCESS_READ) as view:
                compiled = kernel.get()
                later = compiled.find(view, offset, marker) if compiled is not None \
                    else view.rfind(marker, offset)
                if later >= 0:
                    return None
                head = view[offset:min(size, offset + 4096)]
                long_first = (size - offset > MAX_LINE
                              and view.find(b"\n", offset, offset + MAX_LINE + 1) < 0)
        except (OSError, ValueError):  # not a regular file (a pipe, a special file): stream it
            return None
        if not head.strip():
            return None
        if long_first:
            self._too_long(self.line + 1)
        rows = FileRows(self.path, offset, self.line, n, head.split(b"\n", 1)[0])
        raw.seek(size)
        self._buf, self._pos, self._eof = b"", 0, True
        self.line += n
        return rows

    def read_lines(self, n: int) -> tuple[bytearray, int]:
        """The next ``n`` lines as one block, and how many were actually there (< n at EOF)."""
        # One growing bytearray (realloc grows in place on Linux) instead of a list of chunks
        # joined at the end: the frame's bytes are held once, not twice.
        block = bytearray()
        need = n
        got = 0
        compiled = kernel.get()
        while need > 0:
            buf, pos = self._buf, self._pos
            avail = len(buf) - pos
            if compiled is not None:  # one memchr pass, stopping at the n-th newline
                end, count = compiled.line_end(buf, pos, need)
            else:
                # Count newlines in a growing window: a tiny frame must not scan a whole
                # chunk.
                window = min(avail, max(4096, need * 96))
                while True:
                    count = buf.count(b"\n", pos, pos + window)
                    if count >= need or window == avail:
                        break
                    window = min(avail, 2 * window)
                if count >= need:
                    arr = np.frombuffer(buf, np.uint8, count=window, offset=pos)
                    end = pos + int(np.flatnonzero(arr == 10)[need - 1]) + 1
            if count >= need:
                block += memoryview(buf)[pos:end]
                self._pos = end
                got += need
                need = 0
                break
            if avail:
                block += memoryview(buf)[pos:]
            got += count
            need -= count
            self._buf, self._pos = b"", 0
            if len(block) - (block.rfind(b"\n") + 1) > MAX_LINE:  # the current line so far
                self._too_long(self.line + got + 1)
            if self._eof:
                break
            self._buf = self._read_chunk()
        if need > 0 and block and not block.endswith(b"\n"):
            got += 1  # a last line without a newline at end of file still counts
        self.line += got
        return block, got


class _MemReader(io.RawIOBase):
    """A read-only file over a bytes-like object, so pandas reads it without a copy."""

    def __init__(self, data: bytes | bytearray):
        self._mv = memoryview(data)
        self._pos = 0

    def readable(self) -> bool:
        return True

    def readinto(self, b) -> int:
        n = min(len(b), len(self._mv) - self._pos)
        b[:n] = self._mv[self._pos:self._pos + n]
        self._pos += n
        return n


def parse_block(block: bytes | bytearray | FileRows, ncols: int, *, file: str,
                first_line: int, frame: int | None = None, timestep: int | None = None,
                comment: str | None = None) -> np.ndarray:
    """Parse whitespace-separated numeric rows into a float64 array of shape (rows, ncols).

    ``first_line`` is the file line number of the block's first row, for error messages.
    """
    where = dict(file=file, frame=frame, timestep=timestep)
    if isinstance(block, FileRows):
        # any irregularity (row count, width, spacing, a value) sends the rows through the
        # general path below, which also words the error
        arr = _parse_single_spaced(block, ncols) if comment is None else None
        if arr is not None and len(arr) == block.count:
            return arr
        block = block.read()
    # Leading blank lines (data-file sections) would shift the reported line numbers;
    # find them without copying a large block.
    lead = _LEADING_WS.match(block).end()
    if lead == len(block):
        return np.zeros((0, ncols))
    if lead:
        first_line += block.count(b"\n", 0, lead)
        block = block[lead:]
    _check_row_width(block, ncols, first_line, where, comment)
    if comment is None:
        arr = _parse_single_spaced(block, ncols)
        if arr is not None:
            return arr
    import pandas as pd  # ~0.25 s to import: only for what the one-space parsers refuse
    try:
        df = pd.read_csv(io.BufferedReader(_MemReader(block), 1 << 20), sep=r"\s+",
                         header=None, dtype=np.float64, comment=comment, engine="c")
    except pd.errors.ParserError as exc:
        msg = str(exc)
        # "Expected 3 fields in line 5, saw 4": translate the block line to a file line
        m = re.search(r"Expected (\d+) fields in line (\d+), saw (\d+)", msg)
        if m:
            raise InputError(f"line {first_line + int(m.group(2)) - 1} has {m.group(3)} "
                             f"values, expected {ncols}", **where) from None
        raise InputError(f"cannot parse data rows starting at line {first_line}: {msg}",
                         **where) from None
    except pd.errors.EmptyDataError:
        return np.zeros((0, ncols))
    except ValueError as exc:
        bad = _first_non_numeric(block, comment)
        if bad is not None:
            k, line, value = bad
            raise InputError(f"line {first_line + k}: non-numeric value {quoted(value)} in "
                             f"{quoted(line.strip())}", **where) from None
        raise InputError(f"non-numeric value in data rows starting at line {first_line} "
                         f"({exc})", **where) from None
    arr = df.to_numpy(dtype=np.float64)
    if arr.shape[1] != ncols:
        raise InputError(f"data rows starting at line {first_line} have {arr.shape[1]} "
                         f"values, expected {ncols}", **where)
    if np.isnan(arr).any():
        # pandas pads a short row with NaN: tell that apart from a NaN in the file
        _check_all_rows(block, ncols, first_line, where, comment)
    return arr


def _parse_single_spaced(block: bytes | bytearray | FileRows, ncols: int) -> np.ndarray | None:
    """Fast path for what LAMMPS writes: values separated by exactly one space, every line
    with or without one trailing space. pandas' tokenizer on a one-character separator is
    about twice as fast as on ``\\s+``. None (use the general path, which also words the
    errors) unless the block parses into NaN-free rows of the right width.

    No pre-scan is needed: any other spacing (two spaces, a leading space, a tab, a
    trailing space on some lines only) makes an empty field (NaN), a non-numeric field or a
    row of the wrong width, and so the general path."""
    compiled = kernel.get()
    if compiled is not None:
        return _parse_compiled(compiled, block, ncols)
    import pandas as pd  # ~0.25 s to import: only without the compiled kernel
    if isinstance(block, FileRows):
        first = block.first
        source, skip = block.path, block.skip
    else:
        nl = block.find(b"\n")
        first = block[:nl] if nl >= 0 else block
        source, skip = io.BufferedReader(_MemReader(block), 1 << 20), 0
    trailing = first.endswith(b" ")
    width = ncols + 1 if trailing else ncols
    if len(first.split()) != ncols:
        # pandas would read the extra fields of a first row as index levels (a row of
        # 600000 values took minutes): the general path words the error instead
        return None
    try:
        df = pd.read_csv(source, sep=" ", skiprows=skip, header=None, names=range(width),
                         dtype=np.float64, engine="c")
    except (ValueError, pd.errors.ParserError, pd.errors.EmptyDataError):
        return None
    arr = df.to_numpy(dtype=np.float64)
    if trailing:
        if not np.isnan(arr[:, -1]).all():
            return None
        arr = np.ascontiguousarray(arr[:, :ncols])
    if arr.shape[1] != ncols or np.isnan(arr).any():
        return None
    return arr


def _parse_compiled(compiled, block: bytes | bytearray | FileRows,
                    ncols: int) -> np.ndarray | None:
    """:func:`_parse_single_spaced` by the compiled kernel (no pandas): the same layout,
    the same correctly rounded values. None for anything else, as there."""
    if isinstance(block, FileRows):
        try:
            with open(block.path, "rb") as fh:
                size = os.fstat(fh.fileno()).st_size
                if size <= block.offset:
                    return None
                # MAP_POPULATE: the pages of a cached file mapped in one call, not one
                # fault per 64 kB
                flags = mmap.MAP_SHARED | getattr(mmap, "MAP_POPULATE", 0)
                with mmap.mmap(fh.fileno(), 0, flags=flags, prot=mmap.PROT_READ) as view:
                    arr = np.empty((block.count, ncols))
                    end = compiled.parse_rows(view, block.offset, block.count, ncols, arr)
                    # only blank space may follow the rows the header promised
                    if end < 0 or (end < size and (size - end > 4096 or view[end:].strip())):
                        return None
                    return arr
        except (OSError, ValueError):
            return None
    if not block:
        return None
    rows = compiled.line_end(block, 0, len(block))[1] + (0 if block.endswith(b"\n") else 1)
    arr = np.empty((rows, ncols))
    end = compiled.parse_rows(block, 0, rows, ncols, arr)
    return arr if end == len(block) else None


_SCAN_LINES = 1 << 14  # lines a chunk: pandas finds the chunk with the bad value, Python
                      # the line in it


def _first_non_numeric(block: bytes | bytearray,
                       comment: str | None) -> tuple[int, bytes, bytes] | None:
    """(line index in ``block``, the line, its value) of the first value ``float`` refuses,
    or None. Only for an error, yet a chunk at a time: a line-by-line scan in Python took
    ~20 s on 10^6 rows of 8 values here, this ~3 s."""
    import pandas as pd
    newlines = np.flatnonzero(np.frombuffer(block, np.uint8) == 10)
    starts, ends = np.r_[0, newlines + 1], np.r_[newlines, len(block)]  # of each line
    mark = comment.encode() if comment else None
    for s in range(0, len(starts), _SCAN_LINES):
        e = min(s + _SCAN_LINES, len(starts))
        if _all_numeric(pd, block[int(starts[s]):int(ends[e - 1])], comment):
            continue
        # this chunk: line by line (a width error in it is not the value sought)
        for k in range(s, e):
            line = bytes(block[int(starts[k]):int(ends[k])])
            for value in (line.split(mark, 1)[0] if mark else line).split():
                try:
                    float(value)
                except ValueError:
                    return k, line, value
    return None


def _all_numeric(pd, chunk: bytes | bytearray, comment: str | None) -> bool:
    """Whether pandas reads every value of ``chunk`` as a float (an empty chunk: yes)."""
    try:
        pd.read_csv(io.BytesIO(chunk), sep=r"\s+", header=None, dtype=np.float64,
                    comment=comment, engine="c")
    except pd.errors.EmptyDataError:
        return True
    except (ValueError, pd.errors.ParserError):
        return False
    return True


def _check_all_rows(block: bytes, ncols: int, first_line: int, where: dict,
                    comment: str | None) -> None:
    """Count the values on every line (vectorised) and name the first line with the wrong
    number. Blank and comment-only lines are allowed."""
    b = np.frombuffer(block, np.uint8)
    nl = b == 10
    line_id = np.cumsum(nl) - nl
    ws = nl | (b == 32) | (b == 9) | (b == 13)
    if comment:
        h = (b == ord(comment)).astype(np.int64)
        ch = np.cumsum(h)
        starts = np.r_[0, np.flatnonzero(nl) + 1]
        starts = starts[starts < len(b)]
        base = np.zeros(int(line_id[-1]) + 1, np.int64)
        base[line_id[starts]] = ch[starts] - h[starts]
        ws |= (ch - base[line_id]) > 0
    token_start = ~ws & np.r_[True, ws[:-1]]
    counts = np.bincount(line_id[token_start], minlength=int(line_id[-1]) + 1)
    bad = np.flatnonzero((counts != 0) & (counts != ncols))
    if len(bad):
        k = int(bad[0])
        raise InputError(f"line {first_line + k} has {counts[k]} values, expected {ncols}",
                         **where)


def _check_row_width(block: bytes, ncols: int, first_line: int, where: dict,
                     comment: str | None) -> None:
    """Check the first and last rows: pandas infers the width from the first row and pads a
    short last row (a file cut mid-line) with NaN, which could hide in an unused column."""
    nl = block.find(b"\n")
    first = block[:nl] if nl >= 0 else block
    end = len(block)
    while end and block[end - 1] in b" \t\r\n":  # a few trailing bytes, not a copy
        end -= 1
    last_start = block.rfind(b"\n", 0, end) + 1
    for which, row in (("first", first), ("last", block[last_start:end])):
        if comment:
            row = row.split(comment.encode(), 1)[0]
        k = len(row.split())
        if k and k != ncols:
            no = first_line if which == "first" else \
                first_line + block.count(b"\n", 0, last_start)
            raise InputError(f"line {no} has {k} values, expected {ncols}", **where)


def first_bad_row(mask_ok: np.ndarray) -> int | None:
    """Index of the first False in a boolean row mask, or None."""
    bad = np.flatnonzero(~mask_ok)
    return int(bad[0]) if len(bad) else None


def exact_ints(values: np.ndarray, what: str, *, file: str, first_line: int,
               frame: int | None = None, timestep: int | None = None) -> np.ndarray:
    """Convert float values that must be integers (ids, types, image flags) to int64 exactly."""
    v = np.asarray(values, dtype=np.float64)
    # fast check: the cast round-trips exactly (NaN, inf and fractions do not) and the
    # values are below 2^53; the row-wise check below only words the error
    with np.errstate(invalid="ignore"):
        iv = v.astype(np.int64)
    if np.array_equal(iv, v) and (not len(iv) or max(int(iv.max()), -int(iv.min())) < 2 ** 53):
        return iv
    ok = np.isfinite(v) & (v == np.rint(v)) & (np.abs(v) < 2.0 ** 53)
    i = first_bad_row(ok)
    if i is not None:
        x = float(v[i])  # a plain number in the message, not numpy's repr
        if np.isfinite(x) and abs(x) >= 2.0 ** 53:
            # a whole number, but float64 holds integers exactly only up to 2^53
            problem = (f"is {'beyond 2^53' if x > 0 else 'below -2^53'} (read as {x!r}), which "
                       "dem-strain cannot read exactly")
        else:
            problem = f"is not an integer ({x!r})"
        raise InputError(f"{what} on line {first_line + i} {problem}",
                         file=file, frame=frame, timestep=timestep)
    return v.astype(np.int64)


__all__ = ["CHUNK", "GZIP_MAGIC", "open_binary", "FileRows", "FrameStart", "ByteReader",
           "parse_block", "first_bad_row", "exact_ints"]
