"""In-situ analysis of a LAMMPS run: the frames of :meth:`LammpsRun.run` pushed into the one
analysis engine, :class:`dem_strain.trajectory.Trajectory`.

:class:`InSituTrajectory` is a callback for ``LammpsRun.run(..., callback=...)`` (or an
:class:`~dem_strain.protocols.worker.AnalysisWorker`): each frame's snapshot goes to
``Trajectory.add``, so a run analysed in situ and the dumps of the same run analysed by
``dem-strain analyze`` give the same frames and increments. Subclasses add what needs
LAMMPS (:class:`dem_strain.protocols.verify.InSituAnalysis`: the virial, the box, the
inertial number). It pickles, so it can run in the analysis worker and come back with its
state.
"""

from __future__ import annotations

import os
import sys
import time

from ..trajectory import FrameResult, IncrementResult, Trajectory, TrajectoryResult
from .frames import Frame


class InSituTrajectory:
    """Callback for :meth:`LammpsRun.run`: ``Trajectory.add(frame.snapshot)`` on every frame.

    ``rank``: only rank 0 analyses (every rank gets the callback under MPI; in the worker
    mode only rank 0's worker sees frames). ``threads``: 2 builds each frame's network in a
    second thread beside the increment and the stresses (``Trajectory(threads=2)``: the
    same results); None decides on the first frame: 2 in a serial LAMMPS process that may
    use two cores or more (the second core waits for LAMMPS while the callback runs), else
    1 (MPI ranks keep their cores busy, and the analysis worker runs beside LAMMPS). The
    default is 1: on the 2-core VM this was measured on, the callback with the second
    thread took a little less time but the run as a whole was no faster (docs/benchmarks.md).
    ``analysis_s`` sums the time spent in the analysis. :meth:`on_frame` is the hook for
    subclasses.
    """

    def __init__(self, method: str = "fast", rank: int = 0, threads: int | None = 1):
        self.trajectory = Trajectory(method, progress=False, threads=threads or 1)
        self.threads = threads
        self.rank = rank
        self.analysis_s = 0.0

    @property
    def result(self) -> TrajectoryResult:
        """The analyze contract of the frames so far (frames, increments, total)."""
        return self.trajectory.result

    def __call__(self, frame: Frame) -> None:
        if self.rank != 0:
            return
        if self.threads is None:  # decided here: in the process that analyses
            self.threads = self.trajectory.threads = spare_core_threads()
        t0 = time.perf_counter()
        result, increment = self.trajectory.add(frame.snapshot.validated())
        self.on_frame(frame, result, increment)
        self.analysis_s += time.perf_counter() - t0

    @property
    def staged(self) -> bool:
        """Whether the runner may call :meth:`begin_frame` and :meth:`finish_frame` instead
        of the instance: not when a subclass redefines ``__call__``, which then sees every
        frame itself."""
        return type(self).__call__ is InSituTrajectory.__call__

    def begin_frame(self, frame: Frame):
        """The geometric part of the analysis (``Trajectory.begin``) on a frame built before
        LAMMPS computed the forces (``build_frame(..., geometry_only=True)``); the runner
        calls it while LAMMPS computes pair/local in another thread, then
        :meth:`finish_frame` with the complete frame. Changes nothing here."""
        if self.rank != 0:
            return None
        t0 = time.perf_counter()
        begun = self.trajectory.begin(frame.snapshot)
        return begun, time.perf_counter() - t0

    def measure_frame(self, frame: Frame):
        """The force part of the analysis (``Trajectory.measure``: stresses, fabric) on the
        complete frame; the runner calls it in its other thread, after pair/local, while
        :meth:`begin_frame` may still run here. Changes nothing here."""
        if self.rank != 0:
            return None
        t0 = time.perf_counter()
        measured = self.trajectory.measure(frame.snapshot.validated())
        return measured, time.perf_counter() - t0

    def finish_frame(self, frame: Frame, begun, measured=None) -> None:
        """Completes what :meth:`begin_frame` returned (``begun``: that, or the exception it
        raised) and :meth:`measure_frame` (``measured``: that, an exception or None) with
        the complete frame: the same results as calling the instance on ``frame``. A
        failed or mismatched part is done again here, on ``frame``."""
        if self.rank != 0:
            return
        t0 = time.perf_counter()
        snapshot = frame.snapshot.validated()
        if isinstance(measured, tuple):
            measured, seconds = measured
            self.analysis_s += seconds
        else:
            measured = None  # (an exception: measured again below, raised there)
        if isinstance(begun, tuple):
            begun, seconds = begun
            self.analysis_s += seconds
            result, increment = self.trajectory.finish(begun, snapshot, measured)
        else:  # begin_frame raised: add() raises it again (or the error the frame has first)
            result, increment = self.trajectory.add(snapshot)
        self.on_frame(frame, result, increment)
        self.analysis_s += time.perf_counter() - t0

    def on_frame(self, frame: Frame, result: FrameResult,
                 increment: IncrementResult | None) -> None:
        """Called after each frame's analysis, with the LAMMPS frame (nothing here)."""


# Set in the analysis worker's process (protocols.worker): LAMMPS runs on the other core.
IN_ANALYSIS_WORKER = False


def spare_core_threads() -> int:
    """2 when this process may run on two cores or more and nothing of ours keeps the
    second one busy: not in the analysis worker (beside LAMMPS), not under MPI with more
    than one rank (each rank a core); else 1."""
    if IN_ANALYSIS_WORKER:
        return 1
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    if cores < 2:
        return 1
    mpi = sys.modules.get("mpi4py.MPI")
    if mpi is not None:
        try:
            if mpi.Is_initialized() and mpi.COMM_WORLD.Get_size() > 1:
                return 1
        except Exception:  # noqa: BLE001 - MPI in a state we cannot ask: play safe
            return 1
    return 2


__all__ = ["InSituTrajectory", "spare_core_threads"]
