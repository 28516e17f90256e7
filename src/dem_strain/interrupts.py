"""SIGINT and SIGTERM: every command stops within a second or two and keeps what it finished.

* :func:`install` (the CLI does it) makes both signals raise :class:`Interrupted`, a
  ``KeyboardInterrupt`` that knows its signal (exit status 130 for SIGINT, 143 for SIGTERM).
* :func:`deferred`: a signal arriving inside the block is held and raised when the block
  ends, so that what the block writes (one frame's CSV rows, the final renames) is written
  whole or not begun.
* :func:`lammps_section`: while LAMMPS runs (``lmp.file``, ``run N``) the Python handler
  cannot run (the main thread is inside a ctypes call), and when it runs inside a
  ``fix external`` callback an exception raised there is printed and swallowed by ctypes,
  and LAMMPS carries on. So the signal is also written to a wakeup descriptor
  (:func:`signal.set_wakeup_fd`, done by CPython's C-level handler at once); a watcher
  thread reads it and calls ``lammps_force_timeout``, which ends the current ``run`` after
  its current time step (measured: 0.03 s into a 1001-disk ``prepare.in``; the deck's later
  ``run`` commands then last zero steps). The block is :func:`deferred`: ``Interrupted`` is
  raised once LAMMPS has returned and the caller has tidied up.

Without :func:`install` (a user's script) the sections still turn Ctrl-C into a clean stop
of LAMMPS, as long as SIGINT has Python's default handler; other handlers are left alone.
"""

from __future__ import annotations

import signal
import socket
import threading
from contextlib import contextmanager
from typing import Iterator

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """Raised on SIGINT or SIGTERM; ``exit_code`` is 128 + the signal number."""

    def __init__(self, signum: int = signal.SIGINT):
        self.signum = int(signum)
        super().__init__(self.signal_name)

    @property
    def signal_name(self) -> str:
        return signal.Signals(self.signum).name

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


def exit_code(exc: BaseException) -> int:
    """130 for a plain KeyboardInterrupt, 128 + signal for :class:`Interrupted`."""
    return getattr(exc, "exit_code", 130)


def signal_name(exc: BaseException) -> str:
    return getattr(exc, "signal_name", "SIGINT")


_defer = 0
_pending: int | None = None


def _handler(signum, _frame) -> None:
    global _pending
    if _defer:
        if _pending is None:
            _pending = signum
        return
    raise Interrupted(signum)


def install() -> dict:
    """SIGINT and SIGTERM raise :class:`Interrupted` (main thread only). Returns the previous
    handlers, for :func:`restore`."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {s: signal.signal(s, _handler) for s in SIGNALS}


def restore(previous: dict) -> None:
    for s, h in previous.items():
        signal.signal(s, h)


def pending() -> int | None:
    """The signal held by an open :func:`deferred` block, if any."""
    return _pending


@contextmanager
def deferred() -> Iterator[None]:
    """Hold SIGINT/SIGTERM until the block ends, then raise :class:`Interrupted`. If the
    block raised an ordinary exception meanwhile, ``Interrupted`` is raised from it (it is
    likely a consequence of the stop: a deck whose run was cut short fails further on); a
    KeyboardInterrupt or SystemExit goes on as it is."""
    global _defer, _pending
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    taken = {}
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        taken[signal.SIGINT] = signal.signal(signal.SIGINT, _handler)  # a user's script
    _defer += 1
    error: BaseException | None = None
    try:
        yield
    except Exception as exc:  # noqa: BLE001  (re-raised below, or Interrupted from it)
        error = exc
    finally:
        _defer -= 1
        restore(taken)
        signum = None
        if _defer == 0 and _pending is not None:
            signum, _pending = _pending, None
    if signum is not None:
        raise Interrupted(signum) from error
    if error is not None:
        raise error


@contextmanager
def lammps_section(lmp, comm=None) -> Iterator[None]:
    """Run LAMMPS inside: a signal ends LAMMPS's current ``run`` at its next time step (module
    doc) and :class:`Interrupted` is raised when the block ends.

    On several MPI ranks the timeout is not forced (each rank would stop at the step its own
    signal arrived, and the others would wait for it forever): the runner's callback agrees
    on the stop over the ranks and trips ``fix halt`` instead; a deck without callbacks
    (``prepare.in``) then runs to its end before ``Interrupted`` is raised."""
    if (threading.current_thread() is not threading.main_thread()
            or (comm is not None and comm.Get_size() > 1)):
        with deferred():
            yield
        return
    with deferred():
        if _pending is not None:  # already interrupted: do not start LAMMPS
            yield
            return
        reader, writer = socket.socketpair()
        writer.setblocking(False)
        try:
            previous_fd = signal.set_wakeup_fd(writer.fileno(), warn_on_full_buffer=False)
        except (ValueError, OSError):  # not possible here: run without the watcher
            reader.close()
            writer.close()
            yield
            return
        forced = threading.Event()
        caught: list[int] = []

        def watch() -> None:
            while True:
                try:
                    data = reader.recv(64)
                except OSError:
                    return
                if not data or 0 in data:
                    return
                ours = [b for b in data if b in (int(s) for s in SIGNALS)]
                if ours and not forced.is_set():
                    caught.append(ours[0])
                    forced.set()
                    try:
                        lmp.force_timeout()
                    except Exception:  # noqa: BLE001  (LAMMPS gone: nothing to stop)
                        pass

        watcher = threading.Thread(target=watch, name="dem-strain-signal-watch", daemon=True)
        watcher.start()
        try:
            yield
        except Exception as exc:
            if forced.is_set() and caught:
                # LAMMPS failed after our stop cut its run short (a later command of the deck
                # met a run of zero steps): the stop, not the error, is what happened. Said
                # here, not left to the Python-level handler, which may not have run yet.
                raise Interrupted(caught[0]) from exc
            raise
        finally:
            signal.set_wakeup_fd(previous_fd)
            try:
                writer.send(b"\0")
            except OSError:
                pass
            watcher.join(2.0)
            reader.close()
            writer.close()
            if forced.is_set():
                try:
                    lmp.command("timer timeout off")  # the timeout would end every later run
                except Exception:  # noqa: BLE001
                    pass


__all__ = ["Interrupted", "SIGNALS", "deferred", "exit_code", "install", "lammps_section",
           "pending", "restore", "signal_name"]
