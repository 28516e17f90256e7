"""Trajectories in parallel on engines people already run: processes, Dask, MPI.

The analysis of a trajectory is embarrassingly parallel over increments: increment k needs
only frames k-1 and k (the displacement gradient (19) of Kruyt & Rothenburg (1996) is
measured on the network of the frame it starts from), and the total deformation
F = prod (I + theta_k) is composed in order at the end. So the frames are cut into
*overlapping chunks*: chunk c holds frames s_c .. s_{c+1}, and its first frame is the last
frame of chunk c-1, tessellated again so that the chunk's first increment can be measured
(one extra network per chunk). Each chunk runs the serial engine itself,
:class:`~dem_strain.trajectory.Trajectory`, so every number is the serial one bit for bit;
the parent only renumbers the frames and puts the chunks back in order.

Reading is parallel too. An uncompressed multi-frame dump is indexed once (byte offset and
line of every frame header, :func:`dem_strain.readers.index_frames`) and each worker opens
the files at its own first frame; a gzipped dump or a pipe is read once by the parent, which
hands each chunk its frames' bytes; per-frame files are handed out by name. A worker holds
one frame (and the previous frame's network) at a time, whatever the chunk size.

Backends, in the call shape of MDAnalysis (``backend=``, ``n_workers=``, ``client=``):

* ``"serial"``: this process.
* ``"multiprocessing"``: ``n_workers`` processes on this machine.
* ``"dask"``: a ``dask.distributed`` ``client`` (workers must see the dump files, e.g. on a
  shared file system, unless they are gzipped or piped), or a LocalCluster made for the call.
* ``"mpi"``: every rank of ``mpiexec -n N`` runs the same program; rank 0 reads the headers,
  hands out the chunks, computes chunks itself while it waits, and alone holds the result.

A failing chunk names its frame; the chunks still running stop, and the error reported is
the one of the earliest frame (as the serial run would report). On Ctrl-C (or SIGTERM
turned into KeyboardInterrupt) the result keeps every frame up to the first unfinished one.
"""

from __future__ import annotations

import functools
import glob
import os
import signal
import threading
import time
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Iterator

from . import interrupts
from .errors import DemStrainError, InputError
from .trajectory import Trajectory, TrajectoryResult

BACKENDS = ("serial", "multiprocessing", "dask", "mpi")

# Chunks are handed out in frame order. Each costs one more frame (read and tessellated
# again), so few per worker: two (measured on 2 cores: 4 chunks of a 96-frame dump beat 8),
# which still lets a worker that finishes early take the next one. The cap keeps a chunk's
# work, its result in transit and what an interruption loses small on long trajectories.
CHUNKS_PER_WORKER = 2
MAX_CHUNK = 32
# per-contact tables (CSV rows, keep_contacts) come back with the chunk: megabytes per
# increment at 10^4 disks, so such chunks stay short
MAX_CHUNK_WITH_TABLES = 4


# ---------------------------------------------------------------------------------------
# Work units
# ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Segment:
    """Consecutive frames read from one file pair, beginning at ``start`` (None: the files'
    beginning). ``index``: the trajectory's number of the first of them. ``to_end``: the
    frames end the files, so read on to check that nothing follows."""

    atoms: str
    contacts: str
    start: tuple | None
    index: int
    n_frames: int
    to_end: bool


@dataclass(frozen=True)
class Settings:
    """What every chunk needs besides its frames (pickled with each job)."""

    method: str = "fast"
    columns: Any = None
    walls: Any = None
    keep_contacts: bool = False
    wall_kinematics: str = "box"
    non_touching: str = "drop"
    # runs in the worker on each increment, (Increment, IncrementResult) -> payload that
    # comes back with the chunk (must be picklable, e.g. a module-level function)
    increment_hook: Callable | None = None
    timesteps: str = "paired"  # or "common": see readers.read_snapshots


@dataclass(frozen=True)
class Job:
    """Chunk ``number``: frames ``first`` .. ``first + n_frames - 1``. Its first frame's
    results are dropped unless ``emit_first`` (chunk 0): that frame is the previous chunk's."""

    number: int
    first: int
    n_frames: int
    emit_first: bool
    segments: tuple[Segment, ...]
    settings: Settings


@dataclass
class ChunkResult:
    number: int
    frames: list = field(default_factory=list)
    increments: list = field(default_factory=list)
    contact_tables: list = field(default_factory=list)
    payloads: list = field(default_factory=list)
    error: BaseException | None = None
    error_frame: int | None = None
    stopped: bool = False
    wall_s: float = 0.0
    cpu_s: float = 0.0
    worker: str = ""


class _Stopped(Exception):
    """Raised inside a chunk when the parent asked the workers to stop."""


def run_job(job: Job, should_stop: Callable[[], bool] | None = None) -> ChunkResult:
    """Run one chunk through the serial engine; never raises (errors come back named)."""
    t0, c0 = time.perf_counter(), time.process_time()
    from .readers import read_snapshots
    s = job.settings
    current = [job.first]

    def snapshots() -> Iterator:
        for seg in job.segments:
            frames = read_snapshots(seg.atoms, seg.contacts, columns=s.columns,
                                    walls=s.walls, non_touching=s.non_touching,
                                    start=seg.start, index=seg.index,
                                    timesteps=s.timesteps)
            try:
                for n in range(seg.n_frames):
                    if should_stop is not None and should_stop():
                        raise _Stopped
                    current[0] = seg.index + n
                    snap = next(frames, None)
                    if snap is None:
                        raise InputError("the file ends before this frame (did it change "
                                         "while being read?)", file=seg.atoms,
                                         frame=seg.index + n)
                    yield snap
                if seg.to_end:
                    current[0] = seg.index + seg.n_frames
                    if next(frames, None) is not None:
                        raise InputError("more frames than expected (a list of files holds "
                                         "one frame per file)", file=seg.atoms)
            finally:
                frames.close()

    payloads: list = []
    hook = None
    if s.increment_hook is not None:
        def hook(increment, inc):
            payloads.append(s.increment_hook(increment, inc))
    out = ChunkResult(number=job.number, worker=f"{os.uname().nodename}:{os.getpid()}")
    traj = Trajectory(s.method, on_increment=hook, keep_contacts=s.keep_contacts,
                      progress=False, wall_kinematics=s.wall_kinematics)
    try:
        traj.compute(snapshots())
    except _Stopped:
        out.stopped = True
    except Exception as exc:  # noqa: BLE001 - handed to the parent, which raises it
        out.error_frame = current[0]
        if isinstance(exc, DemStrainError):
            if exc.frame is None:
                exc = exc.located(frame=current[0])
        else:
            exc.add_note(f"dem-strain: raised in frame {current[0]} (chunk {job.number})")
        out.error = exc
    else:
        r = traj.result
        frames = [replace(f, frame=job.first + i) for i, f in enumerate(r.frames)]
        out.frames = frames if job.emit_first else frames[1:]
        out.increments = list(r.increments)
        out.contact_tables = list(r.contact_tables)
        out.payloads = payloads
    out.wall_s = time.perf_counter() - t0
    out.cpu_s = time.process_time() - c0
    return out


# ---------------------------------------------------------------------------------------
# Planning: where each frame is, and the chunks
# ---------------------------------------------------------------------------------------

def frame_files(spec) -> list[str] | None:
    """Per-frame files (a glob pattern, a folder or a list naming more than one file), in
    time order by the timestep inside each (:func:`dem_strain.readers.sources.time_ordered`);
    None for one dump of one or many frames."""
    from .readers.sources import time_ordered
    paths = time_ordered(spec)
    return paths if len(paths) > 1 else None


class _Plan:
    """The frames of a trajectory and how a chunk of them is handed to a worker
    (:func:`chunk_jobs` cuts each kind of plan into chunks)."""

    n_frames: int | None  # None for streams (known at the end)


def _timestep_of_entry(entry) -> int:
    return entry.timestep  # an index entry (readers.iter_frame_index)


def _timestep_of_split(item) -> int:
    return item[0]  # (timestep, FrameStart) of readers.split_frames


class _IndexedPlan(_Plan):
    """Uncompressed dumps: frames entered at their byte offsets.

    The index is built as the chunks need it (:meth:`extend_to`), so the workers start on
    the first chunk while the parent indexes the rest. ``n_frames`` is an estimate (file
    size over the first frame's bytes) until the index reaches the end; it only sets the
    chunk size and the bar, never which frames are read."""

    def __init__(self, atoms: str, contacts: str, common: bool = False):
        from .readers import iter_frame_index, unpaired_error
        from .readers.pairing import paired, skip_warner
        self.atoms, self.contacts = atoms, contacts
        self._pairs = paired(
            iter_frame_index(atoms, "ATOMS"), iter_frame_index(contacts, "ENTRIES"),
            _timestep_of_entry, common,
            lambda a, c, k: unpaired_error(None if a is None else a.timestep,
                                           None if c is None else c.timestep,
                                           atoms, contacts, k),
            skip_warner(atoms, contacts, _timestep_of_entry))
        self.ia: list = []
        self.ic: list = []
        self.complete = False
        self.index_s = 0.0
        self.extend_to(1)
        self.n_frames = len(self.ia)
        if not self.complete:
            size = os.path.getsize(contacts)
            first = self.ic[1].start.offset - self.ic[0].start.offset
            self.n_frames = max(len(self.ia), round(size / max(first, 1)))

    def extend_to(self, k: int) -> None:
        """Index through frame ``k`` (or to the end of the files), pairing by timestep."""
        t0 = time.perf_counter()
        try:
            while not self.complete and len(self.ia) <= k:
                pair = next(self._pairs, None)
                if pair is None:
                    self.complete = True
                    self.n_frames = len(self.ia)
                    break
                self.ia.append(pair[0])
                self.ic.append(pair[1])
        finally:
            self.index_s += time.perf_counter() - t0

    def segments(self, a: int, b: int) -> tuple[Segment, ...]:
        return (Segment(self.atoms, self.contacts, (self.ia[a].start, self.ic[a].start), a,
                        b - a + 1, self.complete and b == len(self.ia) - 1),)


class _FilesPlan(_Plan):
    """One frame per file: frame k is the k-th file pair, in timestep order."""

    def __init__(self, atoms: list[str], contacts: list[str], common: bool = False,
                 starts_of: dict[str, int] | None = None):
        # paired by timestep as the serial reader pairs them (one frame a file): the same
        # refusal, or with ``common`` the same files skipped. ``starts_of``: the files'
        # first timesteps, as time_ordered read them
        from .readers import unpaired_error
        from .readers.pairing import paired, skip_warner
        from .readers.sources import describe, first_timestep as read_first

        def first_timestep(path: str) -> int:
            t = None if starts_of is None else starts_of.get(path)
            return read_first(path) if t is None else t
        a_name, c_name = describe(atoms), describe(contacts)
        pairs = list(paired(iter(atoms), iter(contacts), first_timestep, common,
                            lambda a, c, k: unpaired_error(
                                None if a is None else first_timestep(a),
                                None if c is None else first_timestep(c), a_name, c_name, k),
                            skip_warner(a_name, c_name, first_timestep)))
        atoms, contacts = [a for a, _ in pairs], [c for _, c in pairs]
        self.atoms, self.contacts = atoms, contacts
        self.n_frames = len(atoms)

    def segments(self, a: int, b: int) -> tuple[Segment, ...]:
        return tuple(Segment(self.atoms[k], self.contacts[k], None, k, 1, True)
                     for k in range(a, b + 1))


class _StreamPlan(_Plan):
    """Gzipped or piped dumps: read once here, each chunk's frames handed out as bytes."""

    n_frames = None

    def __init__(self, atoms: str, contacts: str, common: bool = False):
        from .readers import split_frames
        self.atoms, self.contacts = atoms, contacts
        self._a = split_frames(atoms, "ATOMS")
        self._c = split_frames(contacts, "ENTRIES")
        self.common = common
        self.read_s = 0.0

    def _timed(self, frames: Iterator) -> Iterator:
        while True:
            t0 = time.perf_counter()
            item = next(frames, None)
            self.read_s += time.perf_counter() - t0
            if item is None:
                return
            yield item

    def frames(self) -> Iterator[tuple]:
        from .readers import unpaired_error
        from .readers.pairing import paired, skip_warner
        for a, c in paired(self._timed(self._a), self._timed(self._c), _timestep_of_split,
                           self.common,
                           lambda a, c, k: unpaired_error(None if a is None else a[0],
                                                          None if c is None else c[0],
                                                          self.atoms, self.contacts, k),
                           skip_warner(self.atoms, self.contacts, _timestep_of_split)):
            yield a[1], c[1]

    @staticmethod
    def segment(atoms: str, contacts: str, frames: list, first: int) -> Segment:
        from .readers import FrameStart
        a0, c0 = frames[0]
        a = FrameStart(frame=a0.frame, line=a0.line,
                       data=b"".join(f[0].data for f in frames))
        c = FrameStart(frame=c0.frame, line=c0.line,
                       data=b"".join(f[1].data for f in frames))
        return Segment(atoms, contacts, (a, c), first, len(frames), True)


def chunk_size_for(n_frames: int | None, n_workers: int, cap: int = MAX_CHUNK) -> int:
    """Increments per chunk: about CHUNKS_PER_WORKER chunks per worker, at most ``cap``
    (8 for a stream, whose length is not known in advance)."""
    if n_frames is None:
        return min(8, cap)
    n_inc = max(n_frames - 1, 1)
    return max(1, min(cap, -(-n_inc // (CHUNKS_PER_WORKER * max(n_workers, 1)))))


def chunk_jobs(plan: _Plan, settings: Settings, size: int) -> Iterator[Job]:
    """The chunks in frame order: chunk c is frames s_c .. s_c + size (overlap of one)."""
    if isinstance(plan, _StreamPlan):
        number, first, buf = 0, 0, []
        for pair in plan.frames():
            buf.append(pair)
            if len(buf) == size + 1:
                seg = plan.segment(plan.atoms, plan.contacts, buf, first)
                yield Job(number, first, len(buf), number == 0, (seg,), settings)
                number, first, buf = number + 1, first + size, [buf[-1]]
        if buf and (number == 0 or len(buf) > 1):
            seg = plan.segment(plan.atoms, plan.contacts, buf, first)
            yield Job(number, first, len(buf), number == 0, (seg,), settings)
        return
    a, number = 0, 0
    while True:
        if isinstance(plan, _IndexedPlan):
            plan.extend_to(a + size + 1)  # one frame past the chunk: is it the last?
            n = len(plan.ia)
        else:
            n = plan.n_frames
        b = min(a + size, n - 1)
        yield Job(number, a, b - a + 1, number == 0, plan.segments(a, b), settings)
        if b >= n - 1:
            return
        a, number = b, number + 1


def make_plan(atoms, contacts, timesteps: str = "paired") -> _Plan:
    """Index, list or stream the two dumps (see the module docstring); ``timesteps``: as
    :func:`dem_strain.readers.read_snapshots` pairs them."""
    from .readers import indexable
    from .readers.sources import time_ordered
    starts_of: dict[str, int] = {}
    fa, fc = time_ordered(atoms, starts_of), time_ordered(contacts, starts_of)
    if (len(fa) > 1) != (len(fc) > 1):
        raise InputError("give per-frame files (a list, a pattern or a folder) for both the "
                         "particles and the contacts, or one dump each")
    common = timesteps == "common"
    if len(fa) > 1:
        return _FilesPlan(fa, fc, common, starts_of)
    a, c = fa[0], fc[0]
    if indexable(a) and indexable(c):
        return _IndexedPlan(a, c, common)
    return _StreamPlan(a, c, common)


# ---------------------------------------------------------------------------------------
# Pools: one small interface over each engine
# ---------------------------------------------------------------------------------------

class _InlinePool:
    """This process (the serial backend on lists or streams; also the driver's own test)."""

    n_workers = 1

    def __init__(self):
        self.done: dict = {}

    def submit(self, job):
        self.done[job.number] = run_job(job)
        return job.number

    def wait(self, handles):
        return list(handles)

    def result(self, handle) -> ChunkResult:
        return self.done.pop(handle)

    def stop(self):
        pass

    def close(self):
        pass


def _ignore_sigint() -> None:
    # the parent handles Ctrl-C for all: it keeps the finished frames, then stops the
    # workers; a worker told to stop (SIGTERM) just ends, whatever handler it inherited
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


# How often a pool's wait for a finished chunk looks up, so that a signal held meanwhile is
# raised within this many seconds (see _between_calls).
WAIT_POLL_S = 0.1


def _between_calls(method):
    """Run a pool method with SIGINT/SIGTERM held (:func:`dem_strain.interrupts.deferred`):
    a signal is raised as Interrupted when the call returns, never inside the executor's
    own Python-level locks. Raised inside ``concurrent.futures.wait`` it once left the lock
    of that wait's event held; the executor's thread then blocked on it for ever, and so did
    the interpreter's exit, which joins that thread."""
    @functools.wraps(method)
    def call(*args, **kwargs):
        with interrupts.deferred():
            return method(*args, **kwargs)
    return call


def _poll(once: Callable[[], Any]) -> list:
    """``once()`` (a wait of at most WAIT_POLL_S for finished chunks, returning them) until
    it returns some, with signals held during each wait (see _between_calls)."""
    while True:
        with interrupts.deferred():
            done = once()
        if done:
            return list(done)


# A process pool's workers: the parent's stop event (set: end the chunk at the next frame)
_stop_event = None


def _pool_worker_init(stop_event) -> None:
    global _stop_event
    _ignore_sigint()
    _stop_event = stop_event


def _run_pool_job(job: Job) -> ChunkResult:
    return run_job(job, None if _stop_event is None else _stop_event.is_set)


# Seconds the process pool's workers get to end their chunk at a frame's end once asked to
# stop, before they are terminated: a frame takes milliseconds to a second or so.
STOP_GRACE_S = 5.0


class _ProcessPool:
    def __init__(self, n_workers: int | None):
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor
        self.n_workers = n_workers or os.cpu_count() or 1
        # fork starts workers at once with everything imported. Where other threads run
        # (a fork could copy a lock one of them holds), a fork server started once, with
        # the analysis modules imported, forks them instead.
        methods = mp.get_all_start_methods()
        if "fork" in methods and threading.active_count() == 1:
            ctx = mp.get_context("fork")
        elif "forkserver" in methods:
            ctx = mp.get_context("forkserver")
            ctx.set_forkserver_preload(["dem_strain.parallel", "dem_strain.readers",
                                        "dem_strain.trajectory", "dem_strain.local"])
        else:
            ctx = mp.get_context("spawn")
        self._stop_event = ctx.Event()
        self._running: set = set()
        self.ex = ProcessPoolExecutor(self.n_workers, mp_context=ctx,
                                      initializer=_pool_worker_init,
                                      initargs=(self._stop_event,))

    @_between_calls
    def submit(self, job):
        handle = self.ex.submit(_run_pool_job, job)
        self._running.add(handle)
        handle.add_done_callback(self._running.discard)
        return handle

    def wait(self, handles):
        from concurrent.futures import FIRST_COMPLETED, wait
        return _poll(lambda: wait(handles, timeout=WAIT_POLL_S,
                                  return_when=FIRST_COMPLETED).done)

    @_between_calls
    def result(self, handle) -> ChunkResult:
        return handle.result()

    @_between_calls
    def stop(self):
        # Ask, then wait: each worker ends its chunk at the next frame's end and sends a
        # stopped result. A worker terminated at once could die in the middle of sending a
        # result, leaving part of a message in the result pipe that the executor's thread
        # then waits on for ever (the shutdown below, and the interpreter's exit, hung).
        # Only workers that do not stop within STOP_GRACE_S are terminated.
        from concurrent.futures import wait
        self._stop_event.set()
        self.ex.shutdown(wait=False, cancel_futures=True)
        # done() and not wait(): a future the executor cancels as it shuts down is done()
        # but never counted as done by wait()
        running = list(self._running)
        deadline = time.monotonic() + STOP_GRACE_S
        while any(not h.done() for h in running) and time.monotonic() < deadline:
            wait(running, timeout=WAIT_POLL_S)
        if any(not h.done() for h in running):
            terminate = getattr(self.ex, "terminate_workers", None)  # Python >= 3.14
            if terminate is not None:
                terminate()
                return
            for p in list((getattr(self.ex, "_processes", None) or {}).values()):
                p.terminate()

    @_between_calls
    def close(self):
        self.ex.shutdown(wait=True)


class _DaskPool:
    def __init__(self, client, n_workers: int | None):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise InputError("backend 'dask' needs dask.distributed: pip install "
                             "'dask[distributed]'") from None
        self.own = None
        if client is None:
            cluster = LocalCluster(n_workers=n_workers or os.cpu_count() or 1,
                                   threads_per_worker=1, processes=True,
                                   dashboard_address=None)
            client = Client(cluster)
            self.own = cluster
        elif isinstance(client, str):
            client = Client(client)
            self.own = client
        self.client = client
        self.n_workers = max(1, sum(client.nthreads().values()))
        self._handles: list = []

    def submit(self, job):
        if any(seg.start is not None and seg.start[0].data is not None
               for seg in job.segments):
            # a stream's bytes go straight to a worker, not through the scheduler's graph
            job = self.client.scatter(job, direct=True)
        f = self.client.submit(run_job, job, pure=False)
        self._handles.append(f)
        return f

    def wait(self, handles):
        from distributed import wait

        def once():
            try:
                return wait(list(handles), timeout=WAIT_POLL_S,
                            return_when="FIRST_COMPLETED").done
            except TimeoutError:  # none finished within the poll
                return None
        return _poll(once)

    @_between_calls
    def result(self, handle) -> ChunkResult:
        return handle.result()

    @_between_calls
    def stop(self):
        pending = [f for f in self._handles if not f.done()]
        if pending:
            self.client.cancel(pending)

    def close(self):
        if self.own is not None:
            if self.own is self.client:
                self.client.close()
            else:
                self.client.close()
                self.own.close()


# MPI: tags of the messages between rank 0 and the others
_JOB, _RESULT, _STOP = 11, 12, 13


def _mpi():
    from mpi4py import MPI
    return MPI


def mpi_rank() -> int:
    """This process's rank in MPI_COMM_WORLD (0 without MPI)."""
    return _mpi().COMM_WORLD.Get_rank()


def mpi_worker() -> None:
    """The loop of ranks > 0: run the chunks rank 0 sends until it sends the end."""
    MPI = _mpi()
    comm = MPI.COMM_WORLD
    _ignore_sigint()
    stop_seen = False

    def should_stop() -> bool:  # checked between frames: a stop is obeyed within a frame
        nonlocal stop_seen
        if not stop_seen and comm.Iprobe(source=0, tag=_STOP):
            comm.recv(source=0, tag=_STOP)
            stop_seen = True
        return stop_seen

    while True:
        job = comm.recv(source=0, tag=_JOB)
        if isinstance(job, int):  # the end: how many stop messages rank 0 sent
            if job and not stop_seen:
                comm.recv(source=0, tag=_STOP)
            break
        if should_stop():
            continue
        res = run_job(job, should_stop)
        if not should_stop():
            comm.send(res, dest=0, tag=_RESULT)
    comm.send(None, dest=0, tag=_RESULT)  # the last message: rank 0 drains up to it


class _MpiPool:
    """Rank 0's side. Each worker rank has up to two chunks sent ahead (it never waits for
    rank 0); chunks beyond that run on rank 0 itself while it waits for results."""

    AHEAD = 2

    def __init__(self):
        MPI = _mpi()
        self.MPI = MPI
        self.comm = MPI.COMM_WORLD
        self.n_workers = self.comm.Get_size()
        self.load = {r: 0 for r in range(1, self.n_workers)}
        self.local: deque = deque()
        self.sends: list = []
        self.done: dict = {}
        self.stopped = False

    def submit(self, job):
        free = [r for r, n in self.load.items() if n < self.AHEAD]
        if free:
            r = min(free, key=lambda q: self.load[q])
            self.sends.append(self.comm.isend(job, dest=r, tag=_JOB))
            self.load[r] += 1
        else:
            self.local.append(job)
        self.sends = [q for q in self.sends if not q.Test()]
        return job.number

    def _receive(self, block: bool) -> list:
        got = []
        status = self.MPI.Status()
        while block or self.comm.Iprobe(source=self.MPI.ANY_SOURCE, tag=_RESULT,
                                        status=status):
            res = self.comm.recv(source=self.MPI.ANY_SOURCE, tag=_RESULT, status=status)
            self.load[status.Get_source()] -= 1
            self.done[res.number] = res
            got.append(res.number)
            block = False
        return got

    def wait(self, handles):
        wanted = set(handles)
        got = self._receive(block=False)
        if got:
            return got
        while self.local:
            job = self.local.popleft()
            if job.number in wanted:
                self.done[job.number] = run_job(job)
                return [job.number]
        return self._receive(block=True)

    def result(self, handle) -> ChunkResult:
        return self.done.pop(handle)

    def stop(self):
        if not self.stopped:
            self.stopped = True
            self.local.clear()
            self.sends += [self.comm.isend(True, dest=r, tag=_STOP) for r in self.load]

    def close(self):
        # every worker gets the end, answers None after its last result: drain up to it
        self.sends += [self.comm.isend(int(self.stopped), dest=r, tag=_JOB)
                       for r in self.load]
        left = set(self.load)
        status = self.MPI.Status()
        while left:
            res = self.comm.recv(source=self.MPI.ANY_SOURCE, tag=_RESULT, status=status)
            if res is None:
                left.discard(status.Get_source())
        self.MPI.Request.Waitall(self.sends)
        self.sends = []


def make_pool(backend: str, n_workers: int | None = None, client=None):
    if backend == "serial":
        return _InlinePool()
    if backend == "multiprocessing":
        return _ProcessPool(n_workers)
    if backend == "dask":
        return _DaskPool(client, n_workers)
    if backend == "mpi":
        return _MpiPool()
    raise InputError(f"unknown backend {backend!r}; use one of {', '.join(BACKENDS)}")


# ---------------------------------------------------------------------------------------
# The driver
# ---------------------------------------------------------------------------------------

class ParallelTrajectory:
    """:class:`~dem_strain.trajectory.Trajectory` over chunks run by ``backend``.

    ``compute(atoms, contacts, columns, walls)`` returns self; ``result`` fills in frame
    order as chunks finish (so after a KeyboardInterrupt it holds every frame up to the first
    unfinished one). ``on_frame(frame, increment_or_None)`` is called here, in frame order.
    ``increment_hook(increment, increment_result) -> payload`` runs in the worker on each
    increment (picklable, e.g. a module-level function); ``on_payload(payload)`` gets each
    payload here, in order, just before its frame's ``on_frame``. Under MPI, ranks other
    than 0 return at once from ``compute`` with ``root`` False and an empty result (they
    run :func:`mpi_worker`).
    """

    def __init__(self, method: str = "fast", on_frame=None, *, increment_hook=None,
                 on_payload=None, keep_contacts: bool = False, progress: bool | None = None,
                 backend: str = "multiprocessing", n_workers: int | None = None, client=None,
                 chunk_size: int | None = None, wall_kinematics: str = "box",
                 non_touching: str = "drop", timesteps: str = "paired"):
        if backend not in BACKENDS:
            raise InputError(f"unknown backend {backend!r}; use one of {', '.join(BACKENDS)}")
        if n_workers is not None and n_workers < 1:
            raise InputError(f"n_workers must be at least 1, got {n_workers}")
        if chunk_size is not None and chunk_size < 1:
            raise InputError(f"chunk_size must be at least 1, got {chunk_size}")
        self.method = method
        self.on_frame = on_frame
        self.increment_hook = increment_hook
        self.on_payload = on_payload
        self.keep_contacts = keep_contacts
        self.progress = progress
        self.backend = backend
        self.n_workers = n_workers
        self.client = client
        self.chunk_size = chunk_size
        self.wall_kinematics = wall_kinematics
        self.non_touching = non_touching
        self.timesteps = timesteps
        self.result = TrajectoryResult()
        self.root = True
        self.stats: dict = {}

    def compute(self, atoms, contacts, columns=None, walls=None) -> "ParallelTrajectory":
        from .readers import ColumnMap
        if self.backend == "mpi" and mpi_rank() != 0:
            self.root = False
            mpi_worker()
            return self
        t0 = time.perf_counter()
        settings = Settings(self.method, ColumnMap.coerce(columns), walls, self.keep_contacts,
                            self.wall_kinematics, self.non_touching, self.increment_hook,
                            self.timesteps)
        if self.backend != "serial":
            import pickle
            try:
                pickle.dumps(settings)
            except Exception as exc:  # noqa: BLE001 - any pickling failure, said plainly
                raise InputError(f"backend {self.backend!r} sends walls= and the increment "
                                 f"hook to other processes, so they must be picklable "
                                 f"(module-level functions, not lambdas): {exc}") from None
        pool = None
        try:
            pool = make_pool(self.backend, self.n_workers, self.client)
            t1 = time.perf_counter()
            plan = make_plan(atoms, contacts, self.timesteps)
            t2 = time.perf_counter()
            tables = self.keep_contacts or self.increment_hook is not None
            size = self.chunk_size or chunk_size_for(
                plan.n_frames, pool.n_workers, MAX_CHUNK_WITH_TABLES if tables else MAX_CHUNK)
            self.stats.update(backend=self.backend, n_workers=pool.n_workers, chunk_size=size,
                              start_s=t1 - t0, plan_s=t2 - t1, n_frames=plan.n_frames)
            self.result.info = self.stats
            # a stream's chunks carry their bytes: fewer in flight keeps the parent's memory
            # (the parent reads the stream alone, so more would only wait anyway)
            limit = pool.n_workers + 2 if plan.n_frames is None else 2 * pool.n_workers + 1
            self._drive(pool, chunk_jobs(plan, settings, size), plan.n_frames, limit)
            self.stats["read_s"] = getattr(plan, "read_s", None)
            self.stats["index_s"] = getattr(plan, "index_s", None)
            self.stats["n_frames"] = len(self.result.frames)
        finally:
            if pool is not None:
                pool.close()
            self.stats["wall_s"] = time.perf_counter() - t0
        return self

    def _drive(self, pool, jobs: Iterator[Job], n_frames: int | None, limit: int) -> None:
        from .progress import progress_bar
        bar = progress_bar(n_frames, self.progress)
        inflight: dict = {}        # handle -> job
        ready: dict = {}           # chunk number -> ChunkResult, waiting for its turn
        next_number = 0
        failure: tuple | None = None   # (frame, exception), the earliest so far
        more = True
        # ``limit`` chunks in flight: no worker waits for its next chunk, memory bounded
        chunk_stats = self.stats.setdefault("chunks", [])
        try:
            while True:
                while more and failure is None and len(inflight) < limit:
                    try:
                        job = next(jobs)
                    except StopIteration:
                        more = False
                        break
                    except DemStrainError as exc:  # a header read here (streams)
                        failure = (exc.frame if exc.frame is not None else 0, exc)
                        more = False
                        break
                    inflight[pool.submit(job)] = job
                if failure is not None:
                    # only a chunk that starts before the failing frame can fail earlier
                    inflight = {h: j for h, j in inflight.items() if j.first < failure[0]}
                if not inflight:
                    break
                for h in pool.wait(list(inflight)):
                    job = inflight.pop(h, None)
                    if job is None:
                        continue
                    try:
                        res = pool.result(h)
                    except Exception as exc:  # noqa: BLE001 - the worker itself failed
                        res = ChunkResult(job.number, error_frame=job.first, error=DemStrainError(
                            f"a worker died while analysing frames {job.first} to "
                            f"{job.first + job.n_frames - 1}: {type(exc).__name__}: {exc}"))
                    if res.stopped:
                        continue
                    chunk_stats.append({"frames": job.n_frames, "wall_s": res.wall_s,
                                        "cpu_s": res.cpu_s, "worker": res.worker})
                    if res.error is not None:
                        if failure is None or res.error_frame < failure[0]:
                            failure = (res.error_frame, res.error)
                        continue
                    ready[res.number] = res
                while failure is None and next_number in ready:
                    res = ready.pop(next_number)
                    self._emit(res)
                    # the bar counts frames finished in order: what an interruption keeps
                    bar.update(len(res.frames))
                    next_number += 1
        except BaseException:
            pool.stop()
            raise
        finally:
            bar.close()
        if failure is not None:
            pool.stop()  # the chunks still running stop
            # the frames before the failing chunk are in self.result, as a serial run's are
            raise failure[1]

    def _emit(self, res: ChunkResult) -> None:
        r = self.result
        first = res.number == 0
        incs = ([None] if first else []) + list(res.increments)
        pays = (([None] if first else []) + list(res.payloads)) if res.payloads else None
        tables = list(res.contact_tables)
        for k, frame in enumerate(res.frames):
            inc = incs[k]
            if inc is not None:
                r.increments.append(inc)
                if tables:
                    r.contact_tables.append(tables.pop(0))
                if self.on_payload is not None and pays is not None:
                    self.on_payload(pays[k])
            r.frames.append(frame)
            if self.on_frame is not None:
                self.on_frame(frame, inc)


def parallel_analyze(atoms, contacts, columns=None, method: str = "fast", walls=None,
                     on_frame=None, *, keep_contacts: bool = False,
                     progress: bool | None = None, backend: str = "multiprocessing",
                     n_workers: int | None = None, client=None,
                     chunk_size: int | None = None) -> TrajectoryResult | None:
    """:func:`dem_strain.analyze` on ``backend`` (None on MPI ranks other than 0)."""
    t = ParallelTrajectory(method, on_frame, keep_contacts=keep_contacts, progress=progress,
                           backend=backend, n_workers=n_workers, client=client,
                           chunk_size=chunk_size).compute(atoms, contacts, columns, walls)
    return t.result if t.root else None


__all__ = ["BACKENDS", "ParallelTrajectory", "parallel_analyze", "run_job", "make_plan",
           "chunk_size_for", "frame_files", "mpi_rank", "mpi_worker"]
