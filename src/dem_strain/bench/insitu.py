"""In-situ cost and MPI: LAMMPS runs with analysis every k steps, one or more ranks.

Run as a program (rank 0 prints one JSON line), serial or under ``mpiexec -n R``::

    python -m dem_strain.bench.insitu --restart prepared.restart --steps 1000 --every 10

``--every 0`` is the bare run (no extraction). With ``--every k`` each extracted frame goes
through the analyze engine, ``Trajectory.add`` (:class:`dem_strain.protocols.insitu.
InSituTrajectory`): network, stress (8) and (4), fabric, identity (25) and the increment
(19), (15) from the previous frame; in the fix-external callback, or with ``--worker`` in the runner's
analysis worker process (``LammpsRun.run(..., worker=...)``). ``--extract-only`` makes the
frames and skips the analysis (with ``--worker``: the cost of the hand-over alone).
``--fixes-only`` runs the callback's fixes (fix external, the virial tally, fix halt) and an
empty callback: what they cost LAMMPS on their own. ``callback_s`` is the time spent in the
runner's fix-external callback (serial callback mode): the wall time added beyond it is what
the run costs LAMMPS otherwise.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from statistics import median
from pathlib import Path

import numpy as np

from ..reports import strict_json
from .scenes import cache_dir


def prepared_restart(n: int, seed: int = 4711, compress_steps: int = 40000,
                     relax_steps: int = 20000) -> Path:
    """A prepared assembly of ``n`` disks (prepare.in via the runner, the deck's default
    steps), cached. Above ~1100 disks the deck caps the box-boundary speed and runs the
    compression for proportionally more steps (x3 at 10^4: 120293). With that, 10^4 disks
    end jammed at P (within 2 %, 3.0 contacts per disk); ``compress_steps=20000`` also ends
    jammed there (3.0 contacts per disk) but 9 % below P, so keep the default for P."""
    from ..protocols import LammpsRun, deck_path
    stem = cache_dir() / f"prepared-{n}-{seed}-{compress_steps}-{relax_steps}"
    restart = stem.with_suffix(".restart")
    if restart.exists():
        return restart
    with LammpsRun(deck_path("prepare"), {"N": n, "seed": seed,
                                          "compress_steps": compress_steps,
                                          "relax_steps": relax_steps, "out": str(stem)}):
        pass
    return restart


def lattice_restart(n: int, seed: int = 4711, overlap=(5e-4, 2e-3)) -> Path:
    """A jammed periodic packing of about ``n`` disks, fast: a triangular lattice (unit
    spacing) of disks with diameters 1 + U(overlap), so every neighbour pair overlaps a
    little, 3 % of the sites left empty. Written with ``read_data`` + ``write_restart``
    (cached), for ``shear.in``. (prepare.in is the physical route; see prepared_restart.)"""
    from ..protocols import LammpsRun
    from ..scenes import SQRT3_2, triangular_lattice_size
    stem = cache_dir() / f"lattice-packing-{n}-{seed}"
    restart = stem.with_suffix(".restart")
    if restart.exists():
        return restart
    rng = np.random.default_rng(seed)
    nx, ny = triangular_lattice_size(n)
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="xy")
    pos = np.column_stack([(i + 0.5 * (j % 2)).ravel() + 0.25, (j * SQRT3_2).ravel() + 0.25])
    keep = rng.random(len(pos)) >= 0.03
    pos = pos[keep]
    diam = 1.0 + rng.uniform(*overlap, len(pos))
    lines = ["dem_strain bench lattice packing", "", f"{len(pos)} atoms", "1 atom types", "",
             f"0 {nx} xlo xhi", f"0 {float(ny * SQRT3_2)!r} ylo yhi", "-0.5 0.5 zlo zhi", "",
             "Atoms # sphere", ""]
    lines += [f"{k + 1} 1 {d!r} 1.0 {x!r} {y!r} 0.0" for k, (d, (x, y))
              in enumerate(zip(diam.tolist(), pos.tolist()))]
    data = stem.with_suffix(".data")
    data.write_text("\n".join(lines) + "\n")
    with LammpsRun() as lr:
        lr.commands([
            "units lj", "dimension 2", "boundary p p p", "atom_style sphere",
            "comm_modify vel yes", "newton off", f"read_data {data}",
            "set group all density/disc 1.0", "velocity all set 0.0 0.0 0.0",
            "pair_style granular",
            "pair_coeff * * hooke 1.0e4 50.0 tangential linear_history 5.0e3 1.0 0.5 "
            "damping mass_velocity",
            "fix 2d all enforce2d", "run 0", f"write_restart {restart}"])
    return restart


def summary(analysis) -> dict:
    """What the in-situ benchmark reports of an :class:`InSituTrajectory` (the analyze
    engine on every frame): frames, analysis time, the first frame's stress (8), the first
    increment (19), the composed F and the last stress."""
    r = analysis.result
    out = {"frames": len(r.frames), "analysis_s": analysis.analysis_s}
    if r.frames:
        f0 = r.frames[0]
        out.update(first={"stress": np.asarray(f0.stress).tolist(), "timestep": f0.timestep,
                          "n_particles": f0.n_particles, "n_contacts": f0.n_contacts},
                   first_increment=np.asarray(r.increments[0].displacement_gradient).tolist()
                   if r.increments else None, F=r.deformation_gradient.tolist(),
                   last_stress=np.asarray(r.frames[-1].stress).tolist())
    return out


def _nothing(frame) -> None:
    """The extraction-only callback: the frame is made, then dropped."""


def _bench_run(fixes_only: bool):
    """LammpsRun with the time spent in its fix-external callback summed
    (``callback_s``); with ``fixes_only`` the callback makes no frame (it returns at once
    on every step), so the run has the fixes and nothing else."""
    from ..protocols import LammpsRun

    class BenchRun(LammpsRun):
        callback_s = 0.0

        def _on_step(self, *args) -> None:
            if fixes_only:
                args[-1][:] = 0.0  # fix external adds this array to the forces: nothing
                return
            t0 = time.perf_counter()
            super()._on_step(*args)
            self.callback_s += time.perf_counter() - t0

    return BenchRun


def run(restart: str, steps: int, every: int, gammadot: float = 1e-3,
        dump_every: int | None = None, dump_dir: str | None = None,
        worker: bool = False, extract_only: bool = False, fixes_only: bool = False) -> dict:
    """One LAMMPS run of ``steps``; analysis every ``every`` steps (0: bare run), in the
    callback, or with ``worker`` in the runner's analysis worker process on another core
    (``LammpsRun.run(..., worker=AnalysisWorker(analysis))``: the callback only copies the
    raw arrays into shared memory; rank 0 only under MPI). ``extract_only``: the frames are
    made (in the callback, or in the worker) and the analysis is skipped. The worker is
    started before the clock (once per worker; ``worker_start_s``); the wall time runs
    until the worker has finished the last frame. ``fixes_only``: the callback's fixes and
    an empty callback (no frame, no analysis)."""
    if fixes_only and (worker or extract_only or dump_every or not every):
        raise ValueError("fixes_only needs every > 0, without worker, extract_only or dumps")
    from ..protocols import deck_path
    from ..protocols.insitu import InSituTrajectory
    from ..protocols.worker import AnalysisWorker
    analysis = None if extract_only or fixes_only else InSituTrajectory()
    wk = AnalysisWorker(analysis) if every and worker else None
    out = {}
    with _bench_run(fixes_only)(deck_path("shear"), {"restart": restart, "steps": 0,
                                                     "gammadot": gammadot}) as lr:
        if wk is not None and lr.rank == 0:
            t0 = time.perf_counter()
            wk.start()
            out["worker_start_s"] = time.perf_counter() - t0
        kwargs = {}
        if dump_every:
            kwargs = {"dump_every": dump_every, "dump_dir": dump_dir}
        if wk is not None:
            kwargs["worker"] = wk
        elif every:
            kwargs["callback"] = analysis if analysis is not None else _nothing
        t0 = time.perf_counter()
        c0 = time.process_time()
        lr.run(steps, analyze_every=every or None, keep=False, **kwargs)
        wall = time.perf_counter() - t0
        cpu = time.process_time() - c0
        ranks = 1 if lr.comm is None else lr.comm.Get_size()
        rank = lr.rank
        natoms = int(lr.lmp.get_natoms())
    if wk is not None:
        analysis = wk.finish()  # the analysis as the worker left it (None off rank 0)
    out.update({"steps": steps, "every": every, "ranks": ranks, "wall_s": wall,
                "cpu_s": cpu, "natoms": natoms, "worker": wk is not None,
                "extract_only": extract_only, "fixes_only": fixes_only,
                "callback_s": lr.callback_s})
    if analysis is not None:
        out.update(summary(analysis))
    else:
        out.update(frames=0, analysis_s=0.0)
    out["rank"] = rank
    return out


def alternate(restart: str, steps: int, every: int, segments: int,
              gammadot: float = 1e-3, overlap_too: bool = False,
              extract_too: bool = False, two_threads_too: bool = False) -> dict:
    """Added wall time of the callback mode measured in one LAMMPS process: segments of
    ``steps`` steps, bare and with the analysis every ``every`` steps in the callback, one
    after the other (bare, callback, bare, ..., bare: ``segments`` callback segments, each
    between two bare ones), all in one ``LammpsRun`` of one deck, the analysis carried on
    from segment to segment (the increment after a bare segment spans it). Each callback
    segment is compared with the mean of the bare segments before and after it, seconds
    apart, so a drift of the machine's speed between minutes, which separate runs see as
    noise of +-30 % and more, falls on both alike. A segment has a frame at its start,
    every ``every`` steps and at its end (steps / every + 1 frames). Returns each
    segment's wall time, the ratios, their median minus one (``overhead``) and the time
    in the callback (``callback_s``: that of these segments; ``frames`` and
    ``analysis_s`` count every segment's).

    ``overlap_too``: every callback segment is followed by one more with
    ``LammpsRun(overlap=True)`` (pair/local in a second thread while the network is
    built; and a bare segment), compared the same way (``overlap_ratios``,
    ``overlap_overhead``, ``overlap_callback_s``): the two modes side by side.
    ``extract_too``: likewise one more segment with the frames made and not analysed
    (LAMMPS's computes, the frame, the blow-up check: ``extract_ratios``,
    ``extract_overhead``, ``extract_callback_s``), the part of the added time that is not
    the analysis. ``two_threads_too``: likewise one more with the network in a second
    thread (``InSituTrajectory(threads=2)``; the callback segments: the default, one
    thread): ``two_ratios``, ``two_overhead``, ``two_callback_s``."""
    from ..protocols import deck_path
    from ..protocols.insitu import InSituTrajectory
    analysis = InSituTrajectory()
    bare, timed, kinds = [], [], []
    with _bench_run(False)(deck_path("shear"), {"restart": restart, "steps": 0,
                                                 "gammadot": gammadot}) as lr:
        in_callback = {"callback": 0.0, "overlap": 0.0, "extract": 0.0, "two": 0.0}

        def segment(kind: str | None) -> float:
            lr.overlap = kind == "overlap"
            # the same analysis (its state goes on), in one thread or two
            analysis.threads = analysis.trajectory.threads = 2 if kind == "two" else 1
            before = lr.callback_s
            t0 = time.perf_counter()
            if kind:
                lr.run(steps, analyze_every=every, keep=False,
                       callback=_nothing if kind == "extract" else analysis)
            else:
                lr.run(steps, keep=False)
            wall = time.perf_counter() - t0
            if kind:
                in_callback[kind] += lr.callback_s - before
            return wall
        lr.run(steps, keep=False)  # warm-up: the first run's setup, not counted
        bare.append(segment(None))
        kinds_each = (("callback",) + (("overlap",) if overlap_too else ())
                      + (("extract",) if extract_too else ())
                      + (("two",) if two_threads_too else ()))
        for _ in range(segments):
            for kind in kinds_each:
                timed.append(segment(kind))
                kinds.append(kind)
                bare.append(segment(None))
        natoms = int(lr.lmp.get_natoms())
        rank = lr.rank
    all_ratios = [t / (0.5 * (a + b)) for t, a, b in zip(timed, bare, bare[1:])]

    def of(kind):
        return [r for r, k in zip(all_ratios, kinds) if k == kind], \
            [t for t, k in zip(timed, kinds) if k == kind]
    ratios, walls = of("callback")
    out = {"steps": steps, "every": every, "segments": segments, "natoms": natoms,
           "bare_s": bare, "callback_segment_s": walls, "ratios": ratios,
           "overhead": median(ratios) - 1.0, "callback_s": in_callback["callback"],
           "frames_per_segment": steps // every + 1}
    for kind, wanted in (("overlap", overlap_too), ("extract", extract_too),
                         ("two", two_threads_too)):
        if wanted:
            ratios, walls = of(kind)
            out.update({f"{kind}_segment_s": walls, f"{kind}_ratios": ratios,
                        f"{kind}_overhead": median(ratios) - 1.0,
                        f"{kind}_callback_s": in_callback[kind], "segment_kinds": kinds})
    out.update(summary(analysis))
    out["rank"] = rank
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m dem_strain.bench.insitu")
    p.add_argument("--restart")
    p.add_argument("--prepare", type=int, default=None,
                   help="prepare N disks (cached) and print the restart path")
    p.add_argument("--packing", choices=["lattice", "prepare"], default="lattice",
                   help="with --prepare: a jammed lattice packing (fast) or prepare.in")
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--every", type=int, default=0)
    p.add_argument("--gammadot", type=float, default=1e-3)
    p.add_argument("--dump-every", type=int, default=None)
    p.add_argument("--dump-dir", default=None)
    p.add_argument("--worker", "--async", dest="worker", action="store_true",
                   help="analyse in the runner's worker process (rank 0), beside LAMMPS")
    p.add_argument("--extract-only", action="store_true",
                   help="make the frames, analyse nothing")
    p.add_argument("--fixes-only", action="store_true",
                   help="the callback's fixes and an empty callback: no frame")
    p.add_argument("--alternate", type=int, default=0, metavar="K",
                   help="one process: K segments of --steps with the analysis every --every "
                        "steps, each between two bare segments; the added wall time from "
                        "each segment against its neighbours")
    p.add_argument("--overlap-too", action="store_true",
                   help="with --alternate: each callback segment also once more with "
                        "pair/local in a second thread (LammpsRun(overlap=True)), compared "
                        "the same way")
    p.add_argument("--extract-too", action="store_true",
                   help="with --alternate: each callback segment also once more with the "
                        "frames made and not analysed, compared the same way")
    p.add_argument("--two-threads-too", action="store_true",
                   help="with --alternate: each callback segment also once more with the "
                        "network in a second thread (InSituTrajectory(threads=2)), compared "
                        "the same way")
    a = p.parse_args(argv)
    if a.prepare:
        make = lattice_restart if a.packing == "lattice" else prepared_restart
        print(json.dumps({"restart": str(make(a.prepare))}, allow_nan=False))
        return 0
    if a.fixes_only and (a.worker or a.extract_only or a.dump_every or not a.every):
        p.error("--fixes-only needs --every k and goes with no --worker, --extract-only or "
                "--dump-every")
    if a.alternate:
        if a.worker or a.extract_only or a.fixes_only or a.dump_every or not a.every:
            p.error("--alternate needs --every k and goes with no other mode")
        out = alternate(a.restart, a.steps, a.every, a.alternate, a.gammadot, a.overlap_too,
                        a.extract_too, a.two_threads_too)
    else:
        out = run(a.restart, a.steps, a.every, a.gammadot, a.dump_every, a.dump_dir,
                  a.worker, a.extract_only, a.fixes_only)
    if out.pop("rank") == 0:
        print(strict_json(out, indent=None), end="")
    return 0


__all__ = ["prepared_restart", "lattice_restart", "summary", "run", "main"]


if __name__ == "__main__":
    sys.exit(main())
