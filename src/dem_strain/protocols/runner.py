"""Drive a shipped LAMMPS deck through the ``lammps`` Python module and extract snapshots.

:class:`LammpsRun` opens a deck with ``-var`` overrides, then :meth:`LammpsRun.run` does ONE
``run N`` during which a ``fix external pf/callback`` hands control to Python on the wanted
steps (a loop of ``run 1`` would stop fix deform from deforming). On each wanted step the
state is gathered (over MPI ranks with mpi4py) into a
:class:`dem_strain.snapshot.Snapshot`, together with LAMMPS's virial pressure tensor.

Facts about the 22 Jul 2025 wheel this relies on (each is a test in
tests/test_lammps_runner.py):

* ``compute pair/local`` rows line up with ``compute property/local patom1 patom2`` only
  when BOTH use ``cutoff radius``.
* ``pair_style granular`` single() extras: p1 p2 p3 = tangential force on i, p4 = its
  magnitude, p10 p11 p12 = x_i - x_j of the interacting image; ``fx fy`` = NORMAL force on i
  only. The docs call p5-p9 rolling/twisting torques: without rolling/twisting models they
  hold stale or uninitialised values (denormals seen here), so they are never read.
* In the callback at step n the box is the one fix deform set at the end of step n-1: the
  box the step-n forces (and ghost images, hence p10 p11) were computed in. So the first two
  frames of a deforming run share a box; every frame is self-consistent.
* The virial is only tallied on steps some output asked for: ``fix ave/time`` on the
  pressure compute makes LAMMPS tally it on every callback step.
* LAMMPS has no local-style variables ("Unknown variable style: local"), so a ``dump local``
  cannot write normal + tangential summed: contacts.dump is written from Python instead.
* ``run 0`` under ``fix deform ... remap v`` gives ghost atoms no streaming-velocity offset
  (the box rate of a zero-length run is zero), so the damping forces of contacts across the
  periodic boundary are wrong in that state; the setup of a run of >= 1 step has the offset.
  Positions, branches and springs are unaffected. Not in the fix deform docs.
* An exception raised inside a ctypes callback is printed and swallowed; the callback stores
  it and trips an internal variable watched by ``fix halt``, and :meth:`run` re-raises it.

The callback copies raw arrays only (:meth:`LammpsRun._raw_local`);
:func:`dem_strain.protocols.frames.build_frame` makes the frame from them, in the callback or, with ``run(..., worker=...)``, in the analysis
worker process of :mod:`dem_strain.protocols.worker` on another core. With
``overlap=True`` and an :class:`~dem_strain.protocols.insitu.InSituTrajectory` callback,
LAMMPS computes pair/local in a second thread while the frame's network is built on its
geometry (:meth:`LammpsRun._analyze_overlapped`).
"""

from __future__ import annotations

import math
import os
import shlex
import sys
import time
from dataclasses import dataclass, field
from numbers import Integral
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np

from ..errors import InputError, LammpsError
from ..interrupts import lammps_section
from ..interrupts import pending as interrupt_pending
from ..lammps_args import LammpsArgs
from ..lammps_env import import_lammps
from ..snapshot import WALL_NAMES
from ..writers import append_dump_frame
from .frames import Frame, blowup_reason, build_frame, complete_frame, concat_parts

# Prefix of every LAMMPS ID the runner defines, so it never collides with a deck's IDs.
_P = "dsr_"

# Columns asked from compute pair/local, by pair style family. Granular: normal force,
# tangential force, x_i - x_j (p10 p11). gran/hooke/history has 10 extras: dx dy instead.
PAIR_FIELDS = {
    "granular": "fx fy p1 p2 p10 p11",
    "gran": "fx fy p1 p2 dx dy",
}

_UNSET = object()  # a cached value not looked up yet


@dataclass
class _RunPlan:
    start: int
    stop: int
    every: int | None
    dump_every: int | None
    frames: list = field(default_factory=list)

    def wanted(self, step: int) -> tuple[bool, bool]:
        """(analyze?, dump?) at ``step``: every k steps from the start, first and last included."""
        rel = step - self.start
        if rel < 0 or step > self.stop:
            return False, False
        edge = step in (self.start, self.stop)
        an = self.every is not None and (edge or rel % self.every == 0)
        du = self.dump_every is not None and (edge or rel % self.dump_every == 0)
        return an, du


class LammpsRun:
    """A LAMMPS instance running one deck, with in-situ snapshot extraction.

    ``variables`` become ``-var NAME VALUE`` command-line arguments, which take precedence
    over the deck's ``variable NAME index default`` lines. ``comm`` is an mpi4py
    communicator (default: COMM_WORLD when running on more than one rank).
    ``pair`` picks the pair/local columns (see :data:`PAIR_FIELDS`).

    ``overlap``: in a serial run whose callback is ``staged`` (an
    :class:`~dem_strain.protocols.insitu.InSituTrajectory`: ``begin_frame`` and
    ``finish_frame``), LAMMPS computes pair/local (the costliest part of making a frame)
    in a second thread while this one begins the frame's analysis on its geometry
    (``Trajectory.begin``); the callback still finishes each frame before LAMMPS goes on,
    with the plain call's results to the bit. Off by default: on the 2-core VM of
    docs/benchmarks.md it cut the callback's time by a quarter, but the added wall time of
    a run was no smaller, the LAMMPS steps after an overlapped frame running slower by
    about as much (docs/bench/notes.md).
    """

    def __init__(self, deck: str | os.PathLike | None = None,
                 variables: Mapping[str, object] | None = None, *,
                 log: str | None = None, screen: bool = False, comm=None,
                 pair: str = "granular", cmdargs: Sequence[str] = (),
                 max_overlap: float = 0.5, overlap: bool = False):
        self._lammps = import_lammps()
        self.comm = comm if comm is not None else _world_comm()
        if pair not in PAIR_FIELDS:
            raise LammpsError(f"unknown pair family {pair!r}; one of {sorted(PAIR_FIELDS)} "
                              f"('granular' for pair_style granular, 'gran' for the gran/* "
                              f"styles)")
        if variables is not None and not isinstance(variables, Mapping):
            raise LammpsError(f"variables must be a mapping of LAMMPS variable names to "
                              f"values (e.g. {{'kn': 1000.0}}), got "
                              f"{type(variables).__name__}")
        self.pair = pair
        # Largest overlap / smaller radius accepted before a state counts as blown up.
        self.max_overlap = float(max_overlap)
        self.overlap = bool(overlap)
        self._pool = None  # the thread of the overlapped frames, made when first needed
        self._last_frame: Frame | None = None  # the last frame built (for build_frame's like)
        self._defined = False
        self._walls: list[str] | None = None
        self._pending: BaseException | None = None
        self._plan: _RunPlan | None = None
        self._callback: Callable[[Frame], None] | None = None
        self._dump_dir: Path | None = None
        self.natoms0: int | None = None
        self._kn = _UNSET
        self._worker = None
        self._worker_mode = False
        # the callback as the worker left it, after a run(..., worker=True)
        self.worker_callback = None
        # every value and file name reaches LAMMPS through this (lammps_args module doc)
        self._args = LammpsArgs(self.comm)
        self.lmp = None
        try:
            args = self._args.log(log)
            if not screen:
                args += ["-screen", "none"]
            args += self._args.variables(variables)
            args += list(cmdargs)
            try:
                if self.comm is not None and self.comm.Get_size() > 1:
                    self.lmp = self._lammps.lammps(cmdargs=args, comm=self.comm)
                else:
                    self.lmp = self._lammps.lammps(cmdargs=args)
            except Exception as exc:  # the wrapper raises a bare Exception with LAMMPS's text
                raise LammpsError(f"cannot start LAMMPS: {exc}") from None
            if deck is not None:
                self.file(deck)
        except BaseException:
            # a bad value, LAMMPS failing, or a signal while it starts: LAMMPS closed and no
            # private folder or half-written output left behind
            self.close(keep_outputs=False)
            raise

    # -- plain command access, with LAMMPS errors turned into LammpsError --------------------
    @property
    def rank(self) -> int:
        return 0 if self.comm is None else self.comm.Get_rank()

    def command(self, line: str) -> None:
        """One LAMMPS command; a LAMMPS error becomes :class:`LammpsError` with its message."""
        try:
            self.lmp.command(line)
        except Exception as exc:
            msg = self._args.translate(_lammps_message(exc, line))
            if "does not have extra field requested by compute pair/local" in msg:
                # our pair/local asks for pair granular's fields (PAIR_FIELDS)
                msg += (f" (LammpsRun(pair={self.pair!r}) reads "
                        f"'{PAIR_FIELDS[self.pair]}' from compute pair/local; a gran/* pair "
                        f"style (gran/hooke, gran/hooke/history, gran/hertz/history) needs "
                        f"LammpsRun(..., pair='gran'))")
            raise LammpsError(msg) from None

    def commands(self, lines: Iterable[str] | str) -> None:
        if isinstance(lines, str):
            lines = lines.splitlines()
        for line in lines:
            if line.strip():
                self.command(line)

    def file(self, deck: str | os.PathLike) -> None:
        """Execute a deck file (relative paths in it resolve against the working directory)."""
        path = Path(deck)
        if not path.is_file():
            raise LammpsError(f"no LAMMPS deck at {path}")
        try:
            with lammps_section(self.lmp, self.comm):  # a signal stops the deck's runs
                self.lmp.file(str(path))
        except Exception as exc:
            raise LammpsError(self._args.translate(_lammps_message(exc, None)),
                              file=str(path)) from None
        self.natoms0 = self._count_atoms()

    def close(self, keep_outputs: bool = True) -> None:
        """Close LAMMPS; then the files it wrote under an output prefix (a variable given as
        a path that did not exist) are moved to that prefix, when ``keep_outputs``."""
        if getattr(self, "_pool", None) is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        if getattr(self, "lmp", None) is not None:
            self.lmp.close()
            self.lmp = None
        if getattr(self, "_args", None) is not None:
            self._args.close(keep=keep_outputs)

    def __enter__(self) -> "LammpsRun":
        return self

    def __exit__(self, exc_type, *exc) -> None:
        # outputs of a run that raised (or was interrupted) are dropped: never half a result
        self.close(keep_outputs=exc_type is None)

    @property
    def timestep(self) -> int:
        return int(self.lmp.extract_global("ntimestep"))

    def variable(self, name: str):
        """Value of an equal- or string-style LAMMPS variable (None if undefined)."""
        # ask first: extract_variable on an unknown name leaves an error pending in the
        # wrapper that the NEXT library call raises
        if not self.lmp.has_id("variable", name):
            return None
        try:
            return self.lmp.extract_variable(name)
        except Exception:
            return None

    # -- extraction ------------------------------------------------------------------------
    def _define(self) -> None:
        """Computes the extraction needs; defined once, after the deck."""
        if self._defined:
            return
        fields = PAIR_FIELDS[self.pair]
        self.commands([
            # both with `cutoff radius`, else the rows do not line up (test a)
            f"compute {_P}pl all pair/local {fields} cutoff radius",
            f"compute {_P}pp all property/local patom1 patom2 cutoff radius",
            f"compute {_P}press all pressure NULL virial",
            f"compute {_P}ke all ke",
            # halt flag the callback sets when it caught an exception (see module doc)
            f"variable {_P}abort internal 0",
        ])
        self._defined = True

    @property
    def wall_fixes(self) -> tuple[str, ...]:
        """IDs of the deck's wall fixes, walls xlo xhi ylo yhi (its ``wall_fixes`` string
        variable); empty without walls."""
        return tuple(self._wall_fixes())

    def _wall_fixes(self) -> list[str]:
        if self._walls is not None:
            return self._walls
        names = self.variable("wall_fixes")
        self._walls = str(names).split() if names else []
        return self._walls

    def _raw_local(self, copy: bool = True) -> dict[str, np.ndarray]:
        """This rank's raw arrays, as LAMMPS holds them: id, type, x (n, 2), radius, packed
        image flags, pair/local ids (M, 2) and columns (M, 6), one (m, 5) array per wall fix.

        With ``copy=False`` the atom and contact arrays are numpy views into LAMMPS memory,
        valid only until LAMMPS runs on (the caller copies them, e.g. into shared memory).
        """
        out = self._raw_atoms()
        out["pairs"], out["forces"] = self._local_contact_arrays()
        if copy:
            # the views point into LAMMPS memory, reallocated on the next step
            out = {k: np.array(v) for k, v in out.items()}
        for i, wall in enumerate(self._local_walls() if self._wall_fixes() else []):
            out[f"wall{i}"] = wall
        return out

    def _raw_atoms(self) -> dict[str, np.ndarray]:
        """Views of this rank's atom arrays: id, type, x (n, 2), radius, packed image flags."""
        lmp = self.lmp
        n = int(lmp.extract_global("nlocal"))
        npy = lmp.numpy
        return {"id": npy.extract_atom("id")[:n], "type": npy.extract_atom("type")[:n],
                "x": npy.extract_atom("x")[:n, :2], "radius": npy.extract_atom("radius")[:n],
                "image": npy.extract_atom("image")[:n]}

    def _local_contact_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """Views of this rank's property/local (M, 2: id1 id2 as float64) and pair/local
        (M, 6: fnx fny ftx fty dx dy) rows."""
        pairs = self._local_pairs()
        return pairs, self._local_forces(len(pairs))

    def _local_pairs(self) -> np.ndarray:
        """View of this rank's property/local rows (M, 2: id1 id2 as float64)."""
        from lammps import LMP_SIZE_ROWS, LMP_STYLE_LOCAL, LMP_TYPE_ARRAY  # noqa: PLC0415
        lmp = self.lmp
        rows = lmp.extract_compute(f"{_P}pp", LMP_STYLE_LOCAL, LMP_SIZE_ROWS)
        if not rows:
            return np.zeros((0, 2))
        pairs = lmp.numpy.extract_compute(f"{_P}pp", LMP_STYLE_LOCAL, LMP_TYPE_ARRAY)
        return np.asarray(pairs, dtype=float).reshape(rows, 2)

    def _local_forces(self, n_pairs: int) -> np.ndarray:
        """View of this rank's pair/local rows (M, 6: fnx fny ftx fty dx dy), which must be
        as many as the ``n_pairs`` property/local rows (they line up row by row)."""
        from lammps import LMP_SIZE_ROWS, LMP_STYLE_LOCAL, LMP_TYPE_ARRAY  # noqa: PLC0415
        lmp = self.lmp
        # ctypes lets go of the GIL for the call: pair/local runs while another thread works
        rows = lmp.extract_compute(f"{_P}pl", LMP_STYLE_LOCAL, LMP_SIZE_ROWS)
        if rows != n_pairs:
            raise LammpsError(f"pair/local has {rows} rows but property/local {n_pairs}")
        if not rows:
            return np.zeros((0, 6))
        forces = lmp.numpy.extract_compute(f"{_P}pl", LMP_STYLE_LOCAL, LMP_TYPE_ARRAY)
        return np.asarray(forces, dtype=float).reshape(rows, 6)

    def _local_contacts(self) -> np.ndarray:
        """(M, 8) rows id1 id2 fnx fny ftx fty dx dy of this rank."""
        pairs, forces = self._local_contact_arrays()
        return np.column_stack([pairs, forces])

    def _local_walls(self) -> list[np.ndarray]:
        """Per wall fix: (m, 5) rows id fx fy px py of this rank's atoms touching it."""
        from lammps import LMP_STYLE_ATOM, LMP_TYPE_ARRAY  # noqa: PLC0415
        out = []
        n = int(self.lmp.extract_global("nlocal"))
        ids = np.array(self.lmp.numpy.extract_atom("id")[:n], dtype=float)
        for fid in self._wall_fixes():
            arr = self.lmp.numpy.extract_fix(fid, LMP_STYLE_ATOM, LMP_TYPE_ARRAY)
            arr = np.zeros((0, 8)) if arr is None else np.array(arr[:n], dtype=float)
            touch = arr[:, 0] != 0  # column 0 = contact flag
            out.append(np.column_stack([ids[touch], arr[touch, 1], arr[touch, 2],
                                        arr[touch, 4], arr[touch, 5]]))
        return out

    def _frame_meta(self) -> dict:
        """The global part of a frame (box, pressure, kinetic energy, walls), on every rank:
        the pressure and ke computes sum over ranks, so every rank must ask. Raises on lost
        atoms."""
        from lammps import LMP_STYLE_GLOBAL, LMP_TYPE_SCALAR, LMP_TYPE_VECTOR  # noqa: PLC0415
        lmp = self.lmp
        step = self.timestep
        (xlo, ylo, _), (xhi, yhi, _), xy, _, _, periodicity, _ = lmp.extract_box()
        natoms = self._count_atoms()
        if self.natoms0 is not None and natoms != self.natoms0:
            # atoms leave when a run blows up (or through a non-periodic face): say the
            # time step's limit too
            raise LammpsError(f"lost atoms: {self.natoms0 - natoms} of {self.natoms0} (a run "
                              f"that blew up, or atoms out through a non-periodic face); "
                              f"{self._critical_time_step()}", timestep=step)
        walls = None
        if self._wall_fixes():
            vals = [self.variable(n) for n in ("wall_xlo", "wall_xhi", "wall_ylo", "wall_yhi")]
            if any(v is None for v in vals):
                raise LammpsError("deck names wall fixes but not the variables "
                                  "wall_xlo wall_xhi wall_ylo wall_yhi")
            walls = tuple(map(float, vals))
        press = lmp.numpy.extract_compute(f"{_P}press", LMP_STYLE_GLOBAL, LMP_TYPE_VECTOR)
        ke = float(lmp.extract_compute(f"{_P}ke", LMP_STYLE_GLOBAL, LMP_TYPE_SCALAR))
        return {"timestep": step, "bounds": (float(xlo), float(xhi), float(ylo), float(yhi),
                                             float(xy)),
                "periodic": bool(periodicity[0] and periodicity[1]), "natoms": natoms,
                "pressure": (float(press[0]), float(press[1]), float(press[3])),
                "kinetic_energy": ke, "walls": walls, "n_walls": len(self._wall_fixes()),
                "wall_fixes": tuple(self._wall_fixes())}

    def _count_atoms(self) -> int:
        """The atoms LAMMPS holds now, summed over the ranks (every rank must ask).
        ``lmp.get_natoms()`` is LAMMPS's count as of its last thermo output, stale inside a
        run: atoms lost since went unnoticed, and their frames were analysed."""
        n = int(self.lmp.extract_global("nlocal"))
        if self.comm is not None and self.comm.Get_size() > 1:
            n = int(self.comm.allreduce(n))
        return n

    def _check_planar_box(self) -> None:
        """Refuse what the analysis cannot be: a 3D run, or a box periodic in one of x, y
        only (the dump reader refuses the same dumps)."""
        if int(self.lmp.extract_setting("dimension")) != 2:
            raise LammpsError("the deck runs in 3D (dimension 3): dem_strain analyses 2D "
                              "assemblies (dimension 2, with fix enforce2d)",
                              timestep=self.timestep)
        periodicity = self.lmp.extract_box()[5]
        if bool(periodicity[0]) != bool(periodicity[1]):
            flags = ["p" if periodicity[k] else "f" for k in (0, 1)]
            raise LammpsError(f"box is periodic in one direction only (boundary {flags[0]} "
                              f"{flags[1]}); dem_strain needs x and y both periodic or both "
                              f"bounded", timestep=self.timestep)

    def _gather(self, parts):
        if self.comm is None or self.comm.Get_size() == 1:
            return [parts]
        return self.comm.allgather(parts)

    def extract(self) -> Frame:
        """The current state as a :class:`Frame` (gathered over all ranks, on every rank).

        Between runs this does a ``run 0`` (the virial is only valid on a step LAMMPS
        tallied it); inside :meth:`run` it is called in-situ. Under ``fix deform remap v``
        a run-0 state has wrong damping forces on boundary-crossing contacts (module doc):
        take frames from :meth:`run` with ``steps >= 1`` there.
        """
        if self._plan is None:
            return self.run(0, analyze_every=1, keep=True)[0]
        return self._extract()

    def _extract(self) -> Frame:
        meta = self._frame_meta()
        # serially build_frame reads the LAMMPS views and copies them (its gathers by id),
        # before LAMMPS runs on; under MPI the gather pickles copies anyway
        mpi = self.comm is not None and self.comm.Get_size() > 1
        # the frame before's contact order, when its pairs were these (build_frame's like)
        frame = build_frame(concat_parts(self._gather(self._raw_local(copy=mpi))), meta,
                            like=self._last_frame)
        if self._last_frame is not None:  # only the latest frame keeps its pairs and order
            self._last_frame.snapshot._cache.pop("pair_rows", None)
        self._last_frame = frame
        self._check_blowup(frame)
        return frame

    def _check_blowup(self, frame: Frame) -> None:
        bad = blowup_reason(frame, self.max_overlap, self._kn_value())
        if bad:
            raise LammpsError(f"run blew up: {bad}; {self._critical_time_step()}",
                              timestep=frame.timestep)

    def _kn_value(self) -> float | None:
        # the deck's normal stiffness: looked up once per run (a variable lookup per frame
        # costs more than the check it feeds)
        if self._kn is _UNSET:
            self._kn = self._float_variable("kn")
        return self._kn

    def _float_variable(self, name: str) -> float | None:
        value = self.variable(name)
        try:
            return float(value)
        except (TypeError, ValueError):
            return None

    def _critical_time_step(self) -> str:
        """The explicit-integration limit for the stiffest, lightest contact: 2/omega with
        omega = sqrt(2 kn / m_min) (two disks of the smallest mass), and the usual DEM
        choice dt <= t_c / 10, t_c = pi / omega the contact duration."""
        dt = float(self.lmp.extract_global("dt"))
        kn = self._float_variable("kn")
        n = int(self.lmp.extract_global("nlocal"))
        try:
            rmass = np.array(self.lmp.numpy.extract_atom("rmass")[:n], dtype=float)
        except Exception:
            rmass = np.zeros(0)
        m_min = float(rmass.min()) if len(rmass) else math.nan
        if self.comm is not None and self.comm.Get_size() > 1:
            m_min = self.comm.allreduce(m_min if len(rmass) else math.inf, op=_mpi_min())
        if kn is None or not math.isfinite(m_min):
            return f"time step dt = {dt:g} (critical time step unknown: no kn variable)"
        omega = math.sqrt(2.0 * kn / m_min)
        return (f"time step dt = {dt:g}; critical time step 2/omega = {2.0 / omega:.3g}, "
                f"contact time t_c = {math.pi / omega:.3g}: use dt <= {0.1 * math.pi / omega:.3g}")

    # -- the run ---------------------------------------------------------------------------
    def run(self, steps: int, analyze_every: int | None = None,
            callback: Callable[[Frame], None] | None = None, *,
            dump_every: int | None = None, dump_dir: str | os.PathLike = ".",
            keep: bool | None = None, worker=None) -> list[Frame]:
        """One ``run steps`` with extraction at the start, every k steps, and at the end.

        ``callback(frame)`` is called on every rank for every extracted frame. Frames are
        returned too when ``keep`` (default: when no callback is given). ``dump_every=K``
        writes ``atoms.dump`` and ``contacts.dump`` into ``dump_dir`` (rank 0), first and
        last frame included, floats round-tripping exactly (repr), with the wall fixes'
        contacts columns f_ID[1..8] in a walled run; each such run starts the two files
        afresh and writes ``analyze.sh`` beside them, the ``dem-strain analyze`` command
        that reads them back.

        ``worker=True`` (or an :class:`~dem_strain.protocols.worker.AnalysisWorker`) moves
        everything but the copy out of LAMMPS into a separate process on another core: the
        callback here only copies the raw arrays (gathered to rank 0 under MPI) into shared
        memory; the worker assembles the :class:`Frame` (sorting, contact orientation),
        checks for a blow-up, writes the dumps and calls the callback, on rank 0 only, while
        LAMMPS steps on. The frames are the same as in the callback mode. A blow-up or an
        exception in the worker stops the run and is re-raised here with the same message,
        but LAMMPS sees it late, at its next analysis step when the worker keeps up, at
        worst ``slots + 1`` analysis steps after the failing frame (the frames in flight:
        3 with the default 2 slots), so LAMMPS runs that many ``analyze_every`` further
        than in the callback mode; if LAMMPS itself fails meanwhile, the worker's error
        is raised instead, from it.
        run() returns when the worker has finished every frame of the run. With
        ``worker=True`` the worker lives for this run only and the callback (picklable: a
        module-level function or an instance of a module-level class) comes back after the
        last frame as :attr:`worker_callback`; pass an ``AnalysisWorker`` to keep one worker
        (and the callback's state) over several runs. Kept frames come back on rank 0.

        SIGINT or SIGTERM ends LAMMPS's run at its next time step (``lammps_force_timeout``,
        :mod:`dem_strain.interrupts`); frames being analysed are finished (the worker's too,
        and its callback comes back), no new one is begun, then
        :class:`~dem_strain.interrupts.Interrupted` (a KeyboardInterrupt) is raised.
        """
        with lammps_section(self.lmp, self.comm):
            return self._run(steps, analyze_every, callback, dump_every=dump_every,
                             dump_dir=dump_dir, keep=keep, worker=worker)

    def _run(self, steps, analyze_every, callback, *, dump_every, dump_dir, keep,
             worker) -> list[Frame]:
        for name, val in (("steps", steps), ("analyze_every", analyze_every),
                          ("dump_every", dump_every)):
            # a float would have been truncated: run(300.7) ran 300 steps, analyze_every=99.5
            # analysed every 99th
            if val is not None and (isinstance(val, bool) or not isinstance(val, Integral)):
                raise LammpsError(f"{name} must be a whole number of steps, got {val!r}")
        if callback is not None and not callable(callback):
            raise LammpsError(f"callback must be callable (called with each Frame), got "
                              f"{type(callback).__name__} {callback!r}")
        if not (worker is None or isinstance(worker, bool) or hasattr(worker, "start")):
            raise LammpsError(f"worker must be True, False, None or an AnalysisWorker, got "
                              f"{worker!r}")
        steps = int(steps)
        if steps < 0:
            raise LammpsError(f"negative run length {steps}")
        for name, val in (("analyze_every", analyze_every), ("dump_every", dump_every)):
            if val is not None and int(val) < 1:
                raise LammpsError(f"{name} must be >= 1, got {val}")
        self._check_planar_box()
        self._define()
        if self.natoms0 is None:  # commands given by hand, no deck: count from here
            self.natoms0 = self._count_atoms()
        self._kn = _UNSET
        start = self.timestep
        want_any = analyze_every is not None or dump_every is not None
        wk, owned = None, False
        if worker is not None and worker is not False and want_any:
            from .worker import AnalysisWorker  # noqa: PLC0415 (multiprocessing only then)
            if isinstance(worker, AnalysisWorker):
                if callback is not None:
                    raise LammpsError("give the callback to the AnalysisWorker, not to run()")
                wk = worker
            else:
                wk, owned = AnalysisWorker(callback), True
            has_callback = wk.callback is not None
            callback = None
        else:
            has_callback = callback is not None
        keep = not has_callback if keep is None else keep
        self._worker = None
        if wk is not None:
            # the worker checks blow-ups without LAMMPS: everything that check needs, now
            # (the critical time step is a reduction over ranks: every rank takes part)
            config = {"max_overlap": self.max_overlap, "kn": self._kn_value(),
                      "critical": self._critical_time_step(), "keep": keep,
                      "dump_dir": str(Path(dump_dir)) if dump_every is not None else None}
            failed = None
            if self.rank == 0:
                try:
                    wk.begin(config)  # starts the process if need be
                    self._worker = wk
                except BaseException as exc:  # noqa: BLE001 (raised below, on every rank)
                    failed = exc
                    if owned:
                        wk.close()
            if self.comm is not None and self.comm.Get_size() > 1:
                # every rank must know, or the others would run into the first gather alone
                text = self.comm.bcast(_error_text(failed) if failed else None, root=0)
                if text and failed is None:
                    failed = LammpsError(f"the analysis worker on rank 0 did not start: {text}")
            if failed is not None:
                raise failed
        self._worker_mode = wk is not None
        plan = _RunPlan(start, start + steps, analyze_every, dump_every)
        self._plan, self._callback, self._keep = plan, callback, keep
        if dump_every is not None:
            self._dump_dir = Path(dump_dir)
            if self.rank == 0:
                self._dump_dir.mkdir(parents=True, exist_ok=True)
                for name in ("atoms.dump", "contacts.dump"):
                    (self._dump_dir / name).write_text("")
                # the command that reads these dumps back, beside them
                (self._dump_dir / "analyze.sh").write_text(
                    "#!/bin/sh\n# reads the dumps of this folder back (dem-strain analyze)\n"
                    "cd \"$(dirname \"$0\")\" && "
                    + analyze_command(".", self._wall_fixes()) + "\n")
        self._pending = None
        # fix external calls back when ntimestep % ncall == 0 (absolute steps, also in
        # setup): ncall = gcd of everything wanted makes each wanted step a callback step.
        ncall = 0
        for v in (start, start + steps, analyze_every, dump_every):
            if v:
                ncall = math.gcd(ncall, int(v))
        ncall = max(ncall, 1)
        lammps_error = None
        try:
            if want_any:
                self._add_callback_fixes(ncall)
            self.command(f"run {steps}")
        except LammpsError as exc:
            if wk is None:
                raise
            lammps_error = exc  # the worker may know why (a blow-up in a frame in flight)
        except BaseException:
            self._worker, self._worker_mode = None, False
            if owned:
                wk.close()
            raise
        finally:
            if want_any:
                for fid in ("ext", "vir", "halt"):
                    try:
                        self.lmp.command(f"unfix {_P}{fid}")
                    except Exception:
                        pass
            self._plan = None
            try:
                self.lmp.set_internal_variable(f"{_P}abort", 0.0)
            except Exception:
                pass
        if wk is not None:
            self._finish_worker(wk, owned, plan, lammps_error)
        if self._pending is not None:
            err, self._pending = self._pending, None
            raise err
        # LAMMPS's own count is current at a run's end (its last step writes thermo), and
        # asking it needs no agreement between ranks that may have left the run apart
        natoms = int(self.lmp.get_natoms())
        if self.natoms0 is not None and natoms != self.natoms0:
            raise LammpsError(f"lost atoms: {self.natoms0 - natoms} of {self.natoms0}",
                              timestep=self.timestep)
        return plan.frames

    def _add_callback_fixes(self, ncall: int) -> None:
        """The fixes of a run with extraction: the callback every ``ncall`` steps, the
        virial tally it needs, and the halt the callback trips on an error."""
        self.commands([
            f"fix {_P}ext all external pf/callback {ncall} 1",
            # makes LAMMPS tally the virial on every callback step
            f"fix {_P}vir all ave/time {ncall} 1 {ncall} c_{_P}press[*]",
            # checked on the callback steps only, right after the callback (end of the same
            # step): `fix halt 1` measured ~10 % of a bare 10^4-disk run (0.3 ms a step;
            # each check clears and re-arms the computes for the next step)
            f"fix {_P}halt all halt {ncall} v_{_P}abort > 0.5 error continue",
        ])
        self.lmp.set_fix_external_callback(f"{_P}ext", self._on_step, None)

    def _finish_worker(self, wk, owned: bool, plan: _RunPlan,
                       lammps_error: LammpsError | None) -> None:
        """Wait for the worker to finish this run's frames; settle which error run() raises
        (the same on every rank)."""
        self._worker = None
        self._worker_mode = False
        late = None
        if self.rank == 0:
            try:
                plan.frames = wk.sync()
            except BaseException as exc:  # noqa: BLE001 (raised below, on every rank)
                late = exc
            if owned:
                try:
                    self.worker_callback = wk.finish()
                except BaseException as exc:  # noqa: BLE001
                    late = late or exc
                finally:
                    wk.close()
        if self.comm is not None and self.comm.Get_size() > 1:
            # only rank 0 saw the worker's last frames: the others must raise too, or they
            # would wait in the next collective call while rank 0 unwinds
            msg = self.comm.bcast(_error_text(late) if late is not None else None, root=0)
            if msg is not None and late is None:
                late = LammpsError(f"the analysis failed on 1 other MPI rank(s): {msg}")
        if self._pending is None and late is not None:
            self._pending = late
        if self._pending is None and lammps_error is not None:
            self._pending = lammps_error
        elif lammps_error is not None:
            self._pending.__cause__ = lammps_error

    def _on_step(self, _caller, step, nlocal, _tag, _x, fext) -> None:
        fext[:] = 0.0  # fix external adds this array to the forces: add nothing
        plan = self._plan
        if plan is None or self._pending is not None:
            return
        mpi = self.comm is not None and self.comm.Get_size() > 1
        stop = interrupt_pending() is not None
        if mpi:  # every rank stops at the same step, or one would wait for the others forever
            stop = bool(self.comm.allreduce(int(stop)))
        if stop:
            # interrupted: no new frame is begun; fix halt ends the run at this step
            self.lmp.set_internal_variable(f"{_P}abort", 1.0)
            return
        analyze, dump = plan.wanted(int(step))
        if not (analyze or dump):
            return
        try:
            if self._worker_mode:
                self._hand_over(analyze, dump)
            elif analyze and self._overlapping():
                self._analyze_overlapped(dump)
            else:
                frame = self._extract()
                if dump:
                    self._write_dumps(frame)
                if analyze:
                    if self._keep:
                        plan.frames.append(frame)
                    if self._callback is not None:
                        self._callback(frame)
        except BaseException as exc:  # noqa: BLE001  (re-raised by run())
            self._pending = exc  # KeyboardInterrupt too: run() stops LAMMPS, then re-raises
        if self.comm is not None and self.comm.Get_size() > 1:
            # a user callback may fail on one rank only: all ranks must stop together, or
            # the others would wait forever in the next gather
            failed = self.comm.allreduce(int(self._pending is not None))
            if failed and self._pending is None:
                # one more collective, only when something failed: say what it was
                texts = self.comm.allgather(None)
                what = next((t for t in texts if t), "")
                self._pending = LammpsError(f"the analysis failed on {failed} other MPI "
                                            f"rank(s){': ' + what if what else ''}",
                                            timestep=int(step))
            elif failed:
                self.comm.allgather(_error_text(self._pending))
        if self._pending is not None:
            self.lmp.set_internal_variable(f"{_P}abort", 1.0)

    def _overlapping(self) -> bool:
        cb = self._callback
        return (self.overlap and getattr(cb, "staged", False)
                and (self.comm is None or self.comm.Get_size() == 1))

    def _analyze_overlapped(self, dump: bool) -> None:
        """One analysed frame, serially: the second thread has LAMMPS compute pair/local
        (the costliest part of making a frame), completes the frame with its forces and
        runs the callback's ``measure_frame`` (stresses, fabric) on it, while this one
        makes the frame without forces and runs the callback's ``begin_frame`` (network,
        increment) on it; then ``finish_frame`` here. The frame, the dumps, the blow-up
        check and the results are those of the plain path.

        Only the other thread calls into LAMMPS meanwhile; both spend most of the time in
        calls that let go of the GIL (LAMMPS through ctypes, the compiled kernels)."""
        from concurrent.futures import Future  # noqa: PLC0415
        meta = self._frame_meta()
        raw = {k: np.array(v) for k, v in self._raw_atoms().items()}
        for i, wall in enumerate(self._local_walls() if self._wall_fixes() else []):
            raw[f"wall{i}"] = wall
        raw["pairs"] = np.array(self._local_pairs())
        if self._pool is None:
            from concurrent.futures import ThreadPoolExecutor  # noqa: PLC0415
            self._pool = ThreadPoolExecutor(1, thread_name_prefix="dem-strain-frame")
        callback = self._callback
        geometry = Future()  # the frame without forces, handed to the other thread
        job = self._pool.submit(self._complete_frame, raw, meta, geometry)
        time.sleep(0)  # lets go of the GIL: the other thread gets into LAMMPS at once
        try:
            try:
                partial = build_frame(raw, meta, geometry_only=True)
                geometry.set_result(partial)
                begun = callback.begin_frame(partial)
            except Exception as exc:  # noqa: BLE001 (finish_frame begins again: re-raises)
                begun = exc
        finally:
            if not geometry.done():
                geometry.set_result(None)
            # a blow-up raises here; LAMMPS is free again after it
            frame, measured = _join(job)
        if dump:
            self._write_dumps(frame)
        if self._keep:
            self._plan.frames.append(frame)
        callback.finish_frame(frame, begun, measured)

    def _complete_frame(self, raw, meta, geometry) -> tuple[Frame, object]:
        """The frame of the plain path, from the atoms and pairs taken and pair/local's rows
        (it runs here): completed from the frame without forces (``geometry``, a future)
        when there is one, else made afresh; checked for a blow-up. With what the
        callback's ``measure_frame`` made of it (or the exception it raised)."""
        forces = self._local_forces(len(raw["pairs"]))
        partial = geometry.result()
        frame = complete_frame(partial, forces) if partial is not None else None
        if frame is None:
            frame = build_frame(dict(raw, forces=forces), meta)
        self._check_blowup(frame)
        try:
            measured = self._callback.measure_frame(frame)
        except Exception as exc:  # noqa: BLE001 (finish_frame measures again: re-raises)
            measured = exc
        return frame, measured

    def _hand_over(self, analyze: bool, dump: bool) -> None:
        """Worker mode: copy this frame's raw arrays to rank 0 and into the worker's shared
        memory; pick up an error the worker reported on an earlier frame."""
        meta = self._frame_meta()  # every rank: the computes reduce over ranks
        mpi = self.comm is not None and self.comm.Get_size() > 1
        # serially the LAMMPS views go straight into shared memory: one copy
        local = self._raw_local(copy=mpi)
        parts = self.comm.gather(local, root=0) if mpi else [local]
        if self._worker is not None:
            err = self._worker.poll()
            if err is None:
                self._worker.submit(parts, meta, analyze, dump)
                err = self._worker.poll()
            if err is not None:
                raise err

    # -- dumps -----------------------------------------------------------------------------
    def _write_dumps(self, frame: Frame) -> None:
        if self.rank != 0 or self._dump_dir is None:
            return
        append_dump_frame(self._dump_dir, frame.snapshot, frame.atom_types, frame.bounds,
                          frame.wall_fixes)


def analyze_command(dump_dir: str | os.PathLike, wall_fixes: Sequence[str] = ()) -> str:
    """The ``dem-strain analyze`` command that reads the dumps of :meth:`LammpsRun.run`
    (``dump_every``) in ``dump_dir`` back (with the wall fixes' columns when the run has
    walls)."""
    folder = Path(dump_dir)
    # this Python's CLI by its absolute path: a bare dem-strain is not found (exit 127)
    # when the environment that ran LAMMPS is not on PATH
    words = [os.path.abspath(sys.executable), "-m", "dem_strain.cli", "analyze",
             "--atoms", folder / "atoms.dump", "--contacts", folder / "contacts.dump"]
    if wall_fixes:
        words += ["--walls", ",".join(f"{n}={f}" for n, f in zip(WALL_NAMES, wall_fixes))]
    words += ["--json", folder / "analysis.json"]
    return " ".join(shlex.quote(os.fspath(w)) for w in words)


def _join(job):
    """``job.result()``, once the job has ended even if an interrupt comes meanwhile: LAMMPS
    must not step on while the other thread is inside it (the interrupt is raised after)."""
    interrupted = None
    while True:
        try:
            out = job.result()
            break
        except KeyboardInterrupt as exc:
            if job.done():
                raise
            interrupted = exc
    if interrupted is not None:
        raise interrupted
    return out


def _error_text(exc: BaseException) -> str:
    return str(exc) or type(exc).__name__


def _lammps_message(exc: BaseException, line: str | None) -> str:
    msg = str(exc).strip() or type(exc).__name__
    return msg if line is None else f"{msg} (command: {line})"


def _world_comm():
    """mpi4py COMM_WORLD when more than one rank runs; None in a serial run.

    Importing mpi4py is skipped when no MPI launcher set the usual environment variables,
    so a serial run never needs mpi4py.
    """
    launched = any(k in os.environ for k in ("PMI_RANK", "PMI_SIZE", "OMPI_COMM_WORLD_SIZE",
                                              "PMIX_RANK", "HYDRA_CONTROL_FD"))
    if not launched:
        return None
    try:
        from mpi4py import MPI  # noqa: PLC0415
    except ImportError:
        size = int(os.environ.get("PMI_SIZE", os.environ.get("OMPI_COMM_WORLD_SIZE", "1")))
        if size > 1:
            raise LammpsError(
                "running on several MPI ranks needs mpi4py to gather contacts: "
                "pip install mpi4py") from None
        return None
    return MPI.COMM_WORLD


def _mpi_min():
    from mpi4py import MPI  # noqa: PLC0415 (only under MPI)
    return MPI.MIN


__all__ = ["LammpsRun", "PAIR_FIELDS", "analyze_command"]
