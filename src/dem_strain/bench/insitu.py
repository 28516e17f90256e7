"""In-situ cost and MPI: LAMMPS runs with analysis every k steps, one or more ranks.

Run as a program (rank 0 prints one JSON line), serial or under ``mpiexec -n R``::

    python -m dem_strain.bench.insitu --restart prepared.restart --steps 1000 --every 10

``--every 0`` is the bare run (no extraction). With ``--every k`` each extracted frame gets
the full per-frame analysis: network, stress (8), identity (25) and the increment (19) from
the previous frame.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from .scenes import cache_dir


def prepared_restart(n: int, seed: int = 4711, compress_steps: int = 20000,
                     relax_steps: int = 5000) -> Path:
    """A prepared assembly of ``n`` disks (prepare.in via the runner), cached."""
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


def run(restart: str, steps: int, every: int, gammadot: float = 1e-3,
        dump_every: int | None = None, dump_dir: str | None = None) -> dict:
    from ..network import ContactNetwork
    from ..protocols import LammpsRun, deck_path
    from ..tensors import Increment, stress_internal
    from ..trajectory import compose
    state = {"prev": None, "frames": 0, "thetas": [], "stress": [], "analysis_s": 0.0,
             "first": None}

    def analyse(frame):
        t0 = time.perf_counter()
        snap = frame.snapshot
        net = ContactNetwork().compute(snap)
        sigma = np.asarray(stress_internal(snap))
        if state["prev"] is not None:
            theta = np.asarray(Increment(state["prev"]).compute(snap).displacement_gradient)
            state["thetas"].append(theta)
        else:
            state["first"] = {"stress": sigma.tolist(), "timestep": int(snap.timestep),
                              "n_particles": snap.n_particles, "n_contacts": snap.n_contacts}
        state["prev"] = net
        state["stress"].append(sigma)
        state["frames"] += 1
        state["analysis_s"] += time.perf_counter() - t0

    with LammpsRun(deck_path("shear"), {"restart": restart, "steps": 0,
                                        "gammadot": gammadot}) as lr:
        t0 = time.perf_counter()
        c0 = time.process_time()
        kwargs = {}
        if dump_every:
            kwargs = {"dump_every": dump_every, "dump_dir": dump_dir}
        lr.run(steps, analyze_every=every or None, callback=analyse if every else None,
               keep=False, **kwargs)
        wall = time.perf_counter() - t0
        cpu = time.process_time() - c0
        ranks = 1 if lr.comm is None else lr.comm.Get_size()
        rank = lr.rank
        natoms = int(lr.lmp.get_natoms())
    out = {"steps": steps, "every": every, "ranks": ranks, "wall_s": wall, "cpu_s": cpu,
           "natoms": natoms, "frames": state["frames"], "analysis_s": state["analysis_s"]}
    if state["frames"]:
        F = compose(state["thetas"])
        out.update(first=state["first"], first_increment=state["thetas"][0].tolist()
                   if state["thetas"] else None, F=F.tolist(),
                   last_stress=state["stress"][-1].tolist())
    out["rank"] = rank
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m dem_strain.bench.insitu")
    p.add_argument("--restart")
    p.add_argument("--prepare", type=int, default=None,
                   help="prepare N disks (cached) and print the restart path")
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--every", type=int, default=0)
    p.add_argument("--gammadot", type=float, default=1e-3)
    p.add_argument("--dump-every", type=int, default=None)
    p.add_argument("--dump-dir", default=None)
    a = p.parse_args(argv)
    if a.prepare:
        print(json.dumps({"restart": str(prepared_restart(a.prepare))}))
        return 0
    out = run(a.restart, a.steps, a.every, a.gammadot, a.dump_every, a.dump_dir)
    if out.pop("rank") == 0:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
