"""In-situ analysis in a separate process, beside LAMMPS on another core.

:class:`AnalysisWorker` runs a callback ``callback(frame)`` in a process of its own
(``spawn`` start method: a process holding MPI and LAMMPS is never forked). In the LAMMPS
process the fix-external callback of :meth:`LammpsRun.run(..., worker=...)
<dem_strain.protocols.runner.LammpsRun.run>` only copies the raw arrays LAMMPS gives (ids,
positions, radii, image flags, the pair/local and property/local rows) into one of a few
shared-memory slots and sends a small message down a pipe; the worker copies them out, frees
the slot, and does the rest: the :class:`~dem_strain.protocols.frames.Frame` (sorting,
contact orientation), the blow-up check, the dumps, the callback. LAMMPS waits only when
every slot is still full (the worker is behind), so frames are never dropped.

Errors found in the worker (a blow-up, an exception in the callback) come back on the pipe
and are raised by the runner at its next analysis step: they stop LAMMPS one analysis step
after the failing frame when the worker keeps up, ``slots + 1`` at worst (the frames in
flight), instead of at the failing frame as in the callback mode.

The worker ignores SIGINT and SIGTERM: a Ctrl-C reaches the whole process group (SLURM's
SIGTERM every process of the job), and it is the LAMMPS process that decides to stop (it
still lets the worker finish the frames in flight, then frees the shared memory).
"""

from __future__ import annotations

import pickle
import signal
import traceback
from collections import deque
from multiprocessing import shared_memory
from typing import Callable, Mapping, Sequence

import numpy as np

from ..errors import LammpsError
from ..writers import append_dump_frame
from .frames import blowup_reason, build_frame

# Frames in flight: enough to ride out a slow frame, few enough that an error found in the
# worker stops LAMMPS soon.
DEFAULT_SLOTS = 2
_ALIGN = 64


class AnalysisWorker:
    """A process that analyses the frames of :meth:`LammpsRun.run` while LAMMPS steps on.

    ``callback(frame)`` must be picklable (a module-level function, or an instance of a
    module-level class: it is sent to the worker, and sent back by :meth:`finish` with the
    state it gathered). It may be None (only kept frames and dumps). ``slots`` is how many
    frames may wait in shared memory. Start it with :meth:`start` (or let the first run
    start it); under MPI only rank 0 starts one. Use it as a context manager, or call
    :meth:`finish` / :meth:`close`.

    As with every spawned process, the worker imports the main module: a script using it
    must guard its top level with ``if __name__ == "__main__":``. The callback's state
    comes back with :meth:`finish` (the runner's :attr:`LammpsRun.worker_callback` is set
    only when the run made its own worker, ``worker=True``).
    """

    def __init__(self, callback: Callable | None = None, *, slots: int = DEFAULT_SLOTS,
                 start_timeout: float = 300.0):
        if int(slots) < 1:
            raise LammpsError(f"an analysis worker needs at least one slot, got {slots}")
        self.callback = callback
        self.slots = int(slots)
        self.start_timeout = float(start_timeout)
        self.process = None
        self._conn = None
        self._shm: list[shared_memory.SharedMemory | None] = [None] * self.slots
        self._free: deque[int] = deque(range(self.slots))
        self._error: BaseException | None = None

    # -- life cycle ------------------------------------------------------------------------
    @property
    def started(self) -> bool:
        return self.process is not None

    def start(self) -> "AnalysisWorker":
        """Start the process and wait until it has imported the analysis (idempotent)."""
        if self.process is not None:
            return self
        import multiprocessing as mp  # noqa: PLC0415
        try:  # the spawned process gets it pickled: say so before starting one
            pickle.dumps(self.callback)
        except Exception as exc:  # noqa: BLE001 - any pickling failure, said plainly
            raise LammpsError(f"the worker's callback must be picklable (a module-level "
                              f"function, or an instance of a module-level class; not a "
                              f"lambda or a nested function): {exc}") from None
        ctx = mp.get_context("spawn")  # never fork a process holding MPI / LAMMPS
        here, there = ctx.Pipe(duplex=True)
        proc = ctx.Process(target=_worker_main, args=(there, self.callback),
                           name="dem-strain-analysis", daemon=True)
        proc.start()
        there.close()
        self.process, self._conn = proc, here
        kind, payload = self._receive(self.start_timeout, "start")
        if kind != "ready":
            self.close()
            raise _as_error(payload) if kind == "error" else \
                LammpsError(f"the analysis worker did not start ({kind!r})")
        return self

    def finish(self):
        """Wait for the last frame, stop the process; return the callback as the worker
        left it (None if the worker never started, e.g. on MPI ranks other than 0)."""
        if self.process is None:
            return None
        try:
            self._conn.send(("finish",))
            while True:
                kind, payload = self._receive(None, "finish")
                if kind == "done":
                    break
                self._handle(kind, payload)
            self.callback = pickle.loads(payload) if payload is not None else None
            return self.callback
        finally:
            self.close()

    def close(self) -> None:
        """Stop the process (if it still runs) and free the shared memory."""
        proc, self.process = self.process, None
        if self._conn is not None:
            self._conn.close()  # first: the worker sees the end of the pipe and returns
            self._conn = None
        if proc is not None:
            proc.join(timeout=10)
            if proc.is_alive():
                proc.kill()  # it ignores SIGTERM (see _worker_main)
                proc.join(timeout=10)
        for i, shm in enumerate(self._shm):
            if shm is not None:
                _release(shm)
                self._shm[i] = None
        self._free = deque(range(self.slots))

    def __enter__(self) -> "AnalysisWorker":
        return self.start()

    def __exit__(self, exc_type, *_exc) -> None:
        if exc_type is None:
            self.finish()
        else:
            self.close()

    # -- used by the runner ----------------------------------------------------------------
    def begin(self, config: Mapping) -> None:
        """A new run: what the worker needs to check blow-ups and write dumps."""
        self.start()
        self._error = None
        self._conn.send(("run", dict(config)))

    def submit(self, parts: Sequence[Mapping[str, np.ndarray]], meta: Mapping,
               analyze: bool, dump: bool) -> None:
        """Copy one frame's raw arrays (one mapping per MPI rank, joined here) into a free
        slot and tell the worker; waits while every slot is full."""
        while not self._free and self._error is None:
            self._handle(*self._receive(None, "a free slot"))
        if self._error is not None:
            return
        slot = self._free.popleft()
        names = list(parts[0])
        layout, offset = [], 0
        for name in names:
            first = np.asarray(parts[0][name])
            rows = sum(len(p[name]) for p in parts)
            shape = (rows,) + first.shape[1:]
            nbytes = int(np.prod(shape, dtype=np.int64)) * first.dtype.itemsize
            layout.append((name, first.dtype.str, shape, offset))
            offset += -(-nbytes // _ALIGN) * _ALIGN
        shm = self._shm[slot]
        if shm is None or shm.size < offset:
            if shm is not None:
                _release(shm)
            # room to grow: the contact count drifts from frame to frame
            shm = self._shm[slot] = shared_memory.SharedMemory(
                create=True, size=max(int(offset * 1.25) + 65536, 4096))
        for name, dtype, shape, off in layout:
            dst = np.ndarray(shape, dtype=dtype, buffer=shm.buf, offset=off)
            row = 0
            for p in parts:  # the ranks' rows one after the other: no concatenation
                src = p[name]
                dst[row:row + len(src)] = src
                row += len(src)
            del dst  # no view may outlive the copy: the segment could not be closed
        self._conn.send(("frame", slot, shm.name, layout, dict(meta), bool(analyze),
                         bool(dump)))

    def poll(self) -> BaseException | None:
        """Read what the worker said so far without waiting; its error, if any."""
        while self._error is None and self._conn.poll():
            self._handle(*self._receive(None, "a message"))
        return self._error

    def sync(self) -> list:
        """Wait until every frame sent so far is done; return the frames the worker kept
        (``keep``); raise the worker's error, if it had one."""
        self._conn.send(("sync",))
        while True:
            kind, payload = self._receive(None, "the last frames")
            if kind == "synced":
                break
            self._handle(kind, payload)
        frames = list(payload)
        if self._error is not None:
            err, self._error = self._error, None
            raise err
        return frames

    # -- messages --------------------------------------------------------------------------
    def _handle(self, kind, payload) -> None:
        if kind == "free":
            self._free.append(payload)
        elif kind == "error":
            if self._error is None:
                self._error = _as_error(payload)
        else:
            raise LammpsError(f"unexpected message from the analysis worker: {kind!r}")

    def _receive(self, timeout: float | None, waiting_for: str):
        """The next message; an error naming the exit code if the worker died."""
        waited = 0.0
        while not self._conn.poll(0.5):
            waited += 0.5
            if not self.process.is_alive():
                code = self.process.exitcode
                raise LammpsError(f"the analysis worker died (exit code {code}) while the "
                                  f"runner waited for {waiting_for}")
            if timeout is not None and waited >= timeout:
                raise LammpsError(f"the analysis worker did not answer within {timeout:g} s "
                                  f"(waiting for {waiting_for})")
        try:
            return self._conn.recv()
        except EOFError:
            self.process.join(timeout=5)
            raise LammpsError(
                f"the analysis worker stopped (exit code {self.process.exitcode}) while the "
                f"runner waited for {waiting_for}; a script that runs LAMMPS with a worker "
                "must guard its top level with `if __name__ == '__main__':` (the worker is "
                "a spawned process: it imports the main module)") from None


def _release(shm: shared_memory.SharedMemory) -> None:
    try:
        shm.close()
    finally:
        try:
            shm.unlink()
        except FileNotFoundError:
            pass


def _as_error(payload) -> BaseException:
    """The worker's exception, rebuilt; its traceback as a note."""
    blob, text, tb = payload
    exc = None
    if blob is not None:
        try:
            exc = pickle.loads(blob)
        except Exception:  # noqa: BLE001  (an exception class the parent cannot rebuild)
            exc = None
    if exc is None:
        exc = LammpsError(text)
    if tb:
        exc.add_note("raised in the analysis worker:\n" + tb)
    return exc


def _error_payload(exc: BaseException):
    text = str(exc) or type(exc).__name__
    try:
        blob = pickle.dumps(exc)
        pickle.loads(blob)
    except Exception:  # noqa: BLE001
        blob, text = None, f"{type(exc).__name__}: {text}"
    return blob, text, "".join(traceback.format_exception(exc))


# --- the worker process -----------------------------------------------------------------------

def _worker_main(conn, callback) -> None:
    """The worker's loop: frames in, errors and kept frames out (see the module doc)."""
    from . import insitu
    insitu.IN_ANALYSIS_WORKER = True  # LAMMPS runs beside us: no second analysis thread
    # the LAMMPS process decides when to stop (a Ctrl-C reaches the whole process group,
    # SLURM's SIGTERM every process of the job): it finishes the frames in flight with us
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    attached: dict[int, shared_memory.SharedMemory] = {}
    config: dict = {}
    failed = False
    kept: list = []  # sent with the answer to "sync": a big send mid-run would block us
    conn.send(("ready", None))
    try:
        while True:
            msg = conn.recv()
            kind = msg[0]
            if kind == "frame":
                _, slot, name, layout, meta, analyze, dump = msg
                shm = attached.get(slot)
                if shm is None or shm.name != name:  # the runner grew the slot
                    if shm is not None:
                        shm.close()
                    shm = attached[slot] = _attach(name)
                # copy out, free the slot at once: LAMMPS may refill it while we work
                raw = {k: np.ndarray(shape, dtype=dtype, buffer=shm.buf, offset=off).copy()
                       for k, dtype, shape, off in layout}
                conn.send(("free", slot))
                if failed:
                    continue  # the run is stopping: the rest is not analysed
                try:
                    frame = build_frame(raw, meta)
                    bad = blowup_reason(frame, config["max_overlap"], config["kn"])
                    if bad:
                        raise LammpsError(f"run blew up: {bad}; {config['critical']}",
                                           timestep=frame.timestep)
                    if dump and config.get("dump_dir"):
                        append_dump_frame(config["dump_dir"], frame.snapshot,
                                          frame.atom_types, frame.bounds, frame.wall_fixes)
                    if analyze:
                        if config.get("keep"):
                            kept.append(frame)
                        if callback is not None:
                            callback(frame)
                except BaseException as exc:  # noqa: BLE001  (sent to the runner)
                    failed = True
                    conn.send(("error", _error_payload(exc)))
            elif kind == "run":
                config, failed, kept = msg[1], False, []
            elif kind == "sync":
                conn.send(("synced", kept))
                kept = []
            elif kind == "finish":
                try:
                    blob = pickle.dumps(callback)
                except Exception as exc:  # noqa: BLE001
                    conn.send(("error", _error_payload(exc)))
                    blob = None
                conn.send(("done", blob))
                return
    except EOFError:
        return  # the runner went away: nothing to report to
    finally:
        for shm in attached.values():
            shm.close()


def _attach(name: str) -> shared_memory.SharedMemory:
    # Attaching registers the segment with the resource tracker again; spawned processes
    # share the runner's tracker, which keeps a set, so this is a no-op and the runner's
    # unlink unregisters it once. (Unregistering here would make that unlink complain.)
    return shared_memory.SharedMemory(name=name)


__all__ = ["DEFAULT_SLOTS", "AnalysisWorker"]
