"""Writing results: atomically (temp file + rename), so no half-written output is left."""

from __future__ import annotations

import io
import json
import os
import stat
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Iterator

from .errors import InputError, one_line


# --- what an output may be -------------------------------------------------------------------
# Inputs of the running command, by (device, inode): an output that is one of them is refused,
# whatever name it is given (a symlink, ./x, an absolute path).
_INPUTS: dict[tuple[int, int], str] = {}


def protect_inputs(named: dict) -> None:
    """Register the command's input files (``{"--atoms": path or [paths]}``), so that no
    output replaces one of them (:func:`check_output`)."""
    import glob
    for option, value in named.items():
        values = value if isinstance(value, (list, tuple)) else [value]
        for v in values:
            if v is None:
                continue
            text = os.fspath(v)
            for name in (glob.glob(text) if glob.has_magic(text) else [text]) or [text]:
                try:
                    st = os.stat(name)
                except (OSError, ValueError):
                    continue
                if stat.S_ISREG(st.st_mode):
                    _INPUTS[(st.st_dev, st.st_ino)] = f"{option} {one_line(name)}"


def clear_inputs() -> None:
    _INPUTS.clear()


STDOUT = "-"  # the output name for standard output (--json -)


def check_output(path: str | os.PathLike, what: str = "output") -> str:
    """How ``path`` may be written: ``"file"`` (a temporary file renamed onto it),
    ``"stream"`` (a character device such as /dev/null or a terminal, or a FIFO: written in
    place, never renamed over). InputError, saying which, for an input of this command, a
    block device, a socket, a folder or an empty name."""
    text = os.fspath(path)
    if text == "":
        raise InputError(f"{what}: the file name is empty")
    try:
        st = os.stat(text)  # follows a symlink (/dev/stdout -> /proc/self/fd/1 -> ...)
    except FileNotFoundError:
        return "file"
    except OSError as exc:
        raise InputError(f"{what}: cannot use it ({exc.strerror or exc})", file=text) from None
    where = one_line(text)
    source = _INPUTS.get((st.st_dev, st.st_ino))
    if source is not None:
        raise InputError(f"{what} is an input of this command ({source}): refusing to "
                         "overwrite it", file=where)
    mode = st.st_mode
    if stat.S_ISDIR(mode):
        raise InputError(f"{what} is a folder (Is a directory)", file=where)
    if stat.S_ISSOCK(mode):
        raise InputError(f"{what} is a socket: refusing to write to it", file=where)
    if stat.S_ISBLK(mode):
        raise InputError(f"{what} is a block device: refusing to write to it", file=where)
    if stat.S_ISCHR(mode) or stat.S_ISFIFO(mode):
        return "stream"
    if any(p.startswith(("/dev/", "/proc/")) for p in (os.path.abspath(text),
                                                          os.path.realpath(text))):
        # /dev/stdout of a command redirected to a file: write through the descriptor,
        # never rename over the link or the shell's file
        return "stream"
    return "file"


@contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w") -> Iterator[IO]:
    """A handle on a temporary file next to ``path``, renamed onto it when the block ends
    cleanly and removed if it raises: results streamed during a long analysis appear whole
    or not at all.

    ``path`` is checked first (:func:`check_output`): never an input of the command; a
    character device or FIFO (``/dev/null``, ``/dev/stdout``, a pipe) is written in place,
    not renamed over; a symlink to a file keeps the link (the target is replaced). Errors
    name ``path``, not the temporary file. A folder this creates is removed again if the
    block fails and the folder is empty."""
    with OutputSet() as outputs:
        yield outputs.open(path, mode)


class OutputSet:
    """Several outputs that appear together or not at all: each :meth:`open` gives a
    temporary file; leaving the block cleanly renames them all (after every one is fully
    written, so a full disk fails before any rename), an exception removes them all, and
    the folders made for them if left empty."""

    def __init__(self):
        self._files: list[tuple[IO, str | None, Path]] = []  # (handle, temp or None, target)
        self._made: list[Path] = []
        self._files_named: list[str] = []
        self._streams: list[tuple[io.StringIO, IO]] = []  # (buffer, where it goes)

    def __enter__(self) -> "OutputSet":
        return self

    def open(self, path: str | os.PathLike, mode: str = "w", what: str = "output") -> IO:
        kind = check_output(path, what)
        target = Path(path)
        if kind == "stream":
            fh = open(target, mode)
            self._files.append((fh, None, target))
            return fh
        if target.is_symlink():
            target = Path(os.path.realpath(target))
        self._mkdir(target.parent)
        try:
            # the prefix is cut so that the temporary name fits NAME_MAX (255) when the
            # output's own name is up to 255 characters long
            fd, tmp = tempfile.mkstemp(prefix=f".{target.name[:100]}.", suffix=".tmp",
                                       dir=target.parent)
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror, os.fspath(path)) from None
        fh = os.fdopen(fd, mode)
        self._files.append((fh, tmp, target))
        return fh

    def open_stream(self, stream: IO) -> IO:
        """A buffer written to ``stream`` (standard output, for ``--json -``) once every file
        of the set is in place, and never if the block fails: no half record in a pipe."""
        buf = io.StringIO()
        self._streams.append((buf, stream))
        return buf

    def _mkdir(self, folder: Path) -> None:
        missing = []
        p = folder
        while not p.exists() and p != p.parent:
            missing.append(p)
            p = p.parent
        folder.mkdir(parents=True, exist_ok=True)
        self._made += reversed(missing)

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            from .interrupts import deferred
            try:
                with deferred():  # a signal now waits until every output is in place
                    self._commit()
            except BaseException:
                self._discard()
                raise
            return
        self._discard()
        if isinstance(exc, OSError) and exc.filename is None and self._files_named:
            # a write that failed (a full disk): say which outputs were being written
            raise OSError(exc.errno, exc.strerror, ", ".join(self._files_named)) from exc

    def _commit(self) -> None:
        for fh, _, target in self._files:
            _flush_or_name(fh, target)
        for _, tmp, _ in self._files:
            if tmp is not None:
                _ordinary_permissions(tmp)
        for _, tmp, target in self._files:
            if tmp is not None:
                os.replace(tmp, target)
        for buf, stream in self._streams:
            stream.write(buf.getvalue())
            stream.flush()
        self._streams = []

    def _discard(self) -> None:
        self._files_named = [os.fspath(t) for _, _, t in self._files]
        for fh, tmp, _ in self._files:
            try:
                fh.close()
            except OSError:
                pass
            if tmp is not None and os.path.exists(tmp):
                os.unlink(tmp)
        for folder in reversed(self._made):
            try:
                folder.rmdir()  # only if empty
            except OSError:
                pass
        self._files, self._made, self._streams = [], [], []


def _flush_or_name(fh: IO, target: Path) -> None:
    """Close ``fh``; an error (a full disk) names the output, not the temporary file."""
    try:
        fh.close()
    except OSError as exc:
        if exc.filename is None:
            raise OSError(exc.errno, exc.strerror, os.fspath(target)) from None
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` via a temporary file in the same folder and a rename."""
    with atomic_open(path) as fh:
        fh.write(text)
    return Path(path)


def _ordinary_permissions(path: str) -> None:
    """mkstemp makes files 0600; results are ordinary files (0666 less the umask)."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


def atomic_write_json(path: str | os.PathLike, data) -> Path:
    """Write ``data`` as indented, strict JSON (:func:`strict_json`), atomically."""
    return atomic_write_text(path, strict_json(data))


UNDEFINED = "undefined"  # top-level key: JSON path of each null metric -> why it is null


def strict_json(data, indent: int | None = 2) -> str:
    """``data`` as indented JSON with no ``NaN`` or ``Infinity`` in it (RFC 8259; Python's
    ``json`` would write both, which most other readers refuse).

    A number that is not finite becomes ``null``, and a top-level mapping gets the reason
    under ``"undefined"`` (JSON path -> reason), keeping any reason the producer gave there
    already (e.g. "the box did not deform"). ``allow_nan=False`` guards the rest.
    """
    found: dict[str, str] = {}
    clean = _finite_or_null(data, "", found)
    if found and isinstance(clean, dict):
        reasons = dict(clean.get(UNDEFINED) or {})
        for where, why in found.items():
            reasons.setdefault(where, why)
        clean[UNDEFINED] = reasons
    return json.dumps(clean, indent=indent, allow_nan=False) + "\n"


def _finite_or_null(value, where: str, found: dict):
    import math

    import numpy as np
    if isinstance(value, dict):
        return {k: _finite_or_null(v, f"{where}.{k}" if where else str(k), found)
                for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_null(v, f"{where}[{i}]", found) for i, v in enumerate(value)]
    if isinstance(value, np.ndarray):
        return _finite_or_null(value.tolist(), where, found)
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (float, np.floating)):
        if math.isfinite(value):
            return float(value)
        found[where] = ("not defined (NaN)" if math.isnan(value)
                        else "overflow (beyond the float range)")
        return None
    return value


def csv_text(table, float_format: str = "%.17g") -> str:
    """A pandas table as CSV text, floats at full precision (``%.17g``: each value reads back
    as the same double) and -0.0 written as 0 (pandas prints IEEE -0 as ``-0``)."""
    floats = table.select_dtypes("float").columns
    if len(floats):
        table = table.copy()
        table[floats] = table[floats] + 0.0  # -0.0 + 0.0 is +0.0
    return table.to_csv(None, index=False, float_format=float_format)


def format_tensor(name: str, t) -> str:
    """Two aligned rows of a 2x2 tensor, for terminal output."""
    import numpy as np
    a = np.asarray(t)
    pad = " " * len(name)
    return (f"{name} [[{a[0, 0]: .10e} {a[0, 1]: .10e}]\n"
            f"{pad}  [{a[1, 0]: .10e} {a[1, 1]: .10e}]]")


def fresh_folder(prefix: str, parent: str | os.PathLike = ".") -> Path:
    """A new, empty folder ``parent/prefix-YYYYmmdd-HHMMSS`` (``-2``, ``-3``, ... when that
    exists): a default output folder that never overwrites earlier results or committed
    files."""
    import time
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    base = Path(parent) / f"{prefix}-{stamp}"
    path, k = base, 1
    while True:
        try:
            path.mkdir(parents=True)
            return path
        except FileExistsError:
            k += 1
            path = base.with_name(f"{base.name}-{k}")


def remove_if_empty(folder: str | os.PathLike | None) -> None:
    """Remove ``folder`` if it exists and is empty (a default output folder of a run that
    failed before writing anything)."""
    if folder is not None:
        try:
            os.rmdir(folder)
        except OSError:
            pass


__all__ = ["atomic_open", "atomic_write_text", "atomic_write_json", "csv_text", "format_tensor",
           "OutputSet", "check_output", "protect_inputs", "clear_inputs", "strict_json",
           "UNDEFINED",
           "fresh_folder", "remove_if_empty"]
