"""Benchmark tasks, each run in a fresh child process so its peak memory is its own.

``python -m dem_strain.bench.tasks TASK [options]`` prints one JSON line. Tasks:

* ``make-scene --kind K --n N``: build (and cache) a scene and its next frame; no timing.
* ``snapshot --kind K --n N [--frames F]``: frames from memory: validate, network, stress
  (8) and (4), identity (25), and the increment (19) from the scene to its next frame (both
  loaded from the cache), F times (default 3): the per-frame work of a trajectory. Times are
  wall and process CPU seconds of that work alone (with its page faults and system time),
  the median of the frames after the first (steady), the first frame apart; the peak memory
  is the process's.
* ``reference --kind K --n N``: the fast and the networkx/shapely tessellation of the same
  snapshot, and the largest difference of their polygon vectors.
* ``pandas --atoms A --contacts C``: plain pandas parsing of the two files (the baseline).
* ``analyze-frames --atoms A --contacts C``: our reader + analysis, time of each frame.
* ``ovito --atoms A [--threads T]``: OVITO's dump reader + AtomicStrainModifier, per frame.
* ``ovito-strain --atoms A``: OVITO's atomic deformation gradient averaged, last frame vs 0.
* ``parallel-costs --atoms A --contacts C [--sample K]``: per-frame costs of the parallel
  analysis (index, read, network, serial analysis, stream read, gunzip, hand-over).
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from statistics import median

from ..reports import strict_json


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def task_make_scene(a) -> dict:
    from .scenes import next_frame, scene
    s = scene(a.kind, a.n, a.seed)
    next_frame(a.kind, a.n, a.seed)
    return {"n_particles": s.n_particles, "n_contacts": s.n_contacts}


def _frame_work(prev, cur, like=None) -> dict:
    """The per-frame work of a trajectory on snapshot ``cur`` (as a reader hands it over)
    after ``prev`` (the previous frame's network): validate, network, stress and identity,
    increment. Wall and CPU seconds of each part, page faults and system time. ``like``:
    the network handed to ``ContactNetwork.compute`` (``Trajectory.begin`` hands it the
    previous one), its snapshot to ``Snapshot.validated`` (the dump reader hands it the
    previous frame); None validates and makes the network from scratch, as for a frame
    whose contacts changed."""
    import numpy as np
    from ..network import ContactNetwork
    from ..strain import Increment
    from ..trajectory import analyze_frame
    clock = time.perf_counter, time.process_time
    ru0 = resource.getrusage(resource.RUSAGE_SELF)
    stamps = [tuple(c() for c in clock)]
    cur = cur.validated(like=None if like is None else like.snapshot)
    stamps.append(tuple(c() for c in clock))
    net = ContactNetwork().compute(cur, like=like)
    stamps.append(tuple(c() for c in clock))
    frame = analyze_frame(cur, net, 1)
    stamps.append(tuple(c() for c in clock))
    inc = Increment(prev).compute(cur)
    theta = inc.displacement_gradient
    stamps.append(tuple(c() for c in clock))
    ru1 = resource.getrusage(resource.RUSAGE_SELF)
    names = ("validate", "network", "stress+identity", "increment")
    err = float(np.abs(np.asarray(theta) - np.asarray(inc.boundary_displacement_gradient)).max())
    return {"n_particles": cur.n_particles, "n_contacts": cur.n_contacts,
            "wall_s": stamps[-1][0] - stamps[0][0], "cpu_s": stamps[-1][1] - stamps[0][1],
            "parts_s": {k: stamps[i + 1][0] - stamps[i][0] for i, k in enumerate(names)},
            "parts_cpu_s": {k: stamps[i + 1][1] - stamps[i][1] for i, k in enumerate(names)},
            "n_rattlers": frame.n_rattlers, "identity_residual": frame.identity_residual,
            "reused": like is not None and net.graph.pruning is like.graph.pruning,
            "increment_vs_cell": err,
            # the frame's own page faults and system time (the system zeroing fresh pages)
            "frame_minor_faults": ru1.ru_minflt - ru0.ru_minflt,
            "frame_sys_s": ru1.ru_stime - ru0.ru_stime}


def task_snapshot(a) -> dict:
    """Frames of a trajectory from memory. The scene and its next frame come from the scene
    cache (written by ``make-scene``): the process holds what a trajectory holds when a frame
    starts (the previous snapshot and its network, the new snapshot as a reader makes it:
    nothing validated or cached). The new snapshot is analysed ``a.frames`` times, each time
    loaded afresh, as the frames of a trajectory are. The first frame of a process pays for
    fresh memory (the system zeroing the pages it touches first); the later ones reuse the
    memory the frame before freed (glibc keeps it, see ``kernel.py``), as every frame of a
    trajectory but its first does. The figures are the median of the frames after the first
    (the steady per-frame cost), and ``first_frame`` is the first; the peak memory is the
    process's over all frames.

    The next frame has the scene's contacts, so a trajectory reuses the previous frame's
    id table and contact rows (``Snapshot.validated(like=)``, as the dump reader calls it)
    and its network's pruning and rotation system (``ContactNetwork.compute(..., like=)``).
    The frames alternate: odd ones (the first included) from scratch, as when the contacts
    changed since the frame before (``cpu_s``, ``parts_cpu_s``...); even ones handed the
    previous snapshot and network, as the reader and ``Trajectory.begin`` do (``reuse``:
    the same figures of those)."""
    from ..network import ContactNetwork
    from .scenes import next_frame, scene
    ref = scene(a.kind, a.n, a.seed).validated()
    prev = ContactNetwork().compute(ref)
    base_mb = _peak_mb()
    runs = []
    for k in range(max(a.frames, 1)):
        runs.append(_frame_work(prev, next_frame(a.kind, a.n, a.seed),
                                like=prev if k % 2 == 0 and k > 0 else None))
    first = runs[0]
    scratch = [r for k, r in enumerate(runs) if k % 2 == 1] or runs[:1]
    reused = [r for k, r in enumerate(runs) if k % 2 == 0 and k > 0]

    def medians(frames) -> dict:
        out = {key: median(r[key] for r in frames)
               for key in ("wall_s", "cpu_s", "frame_minor_faults", "frame_sys_s")}
        for key in ("parts_s", "parts_cpu_s"):
            out[key] = {k: median(r[key][k] for r in frames) for k in first[key]}
        return out
    out = {k: first[k] for k in ("n_particles", "n_contacts", "n_rattlers",
                                 "identity_residual", "increment_vs_cell")}
    out.update(medians(scratch))
    if reused:
        out["reuse"] = dict(medians(reused), frames=len(reused),
                            all_reused=all(r["reused"] for r in reused),
                            identity_residual=max(r["identity_residual"] for r in reused),
                            increment_vs_cell=max(r["increment_vs_cell"] for r in reused))
    out.update(frames=len(runs), steady_frames=len(scratch), first_frame=first,
               all_cpu_s=[r["cpu_s"] for r in runs], peak_before_mb=base_mb,
               peak_mb=_peak_mb())
    out["half_edge_argsort_cpu_s"] = _half_edge_argsort_cpu_s(prev)
    return out


def _half_edge_argsort_cpu_s(net) -> float:
    """CPU seconds of one numpy argsort of the network's 2E half-edges by (tail, angle), the
    key the numpy path's rotation system sorts (``fast._order_by_vertex_and_angle``), with
    numpy's fastest sort: the yardstick "one sort of its half-edges" for a frame."""
    import numpy as np
    from ..network import fast
    tail, vec = fast.half_edge_tails(net.graph)
    key = tail * 16.0
    key += fast.pseudo_angle(vec)
    del tail, vec
    t0 = time.process_time()
    np.argsort(key)
    return time.process_time() - t0


def task_reference(a) -> dict:
    import numpy as np
    from ..network import ContactNetwork
    from .scenes import scene
    s = scene(a.kind, a.n, a.seed).validated()
    t0 = time.perf_counter()
    fast = ContactNetwork("fast").compute(s)
    t1 = time.perf_counter()
    ref = ContactNetwork("reference").compute(s)
    t2 = time.perf_counter()
    diff = float(np.abs(fast.polygon_vectors - ref.polygon_vectors).max())
    return {"n_particles": s.n_particles, "n_contacts": s.n_contacts, "fast_s": t1 - t0,
            "reference_s": t2 - t1, "max_polygon_vector_difference": diff,
            "peak_mb": _peak_mb()}


def task_pandas(a) -> dict:
    import pandas as pd
    t0 = time.perf_counter()
    rows = 0
    for path in (a.atoms, a.contacts):
        df = pd.read_csv(path, sep=r"\s+", skiprows=9, header=None)
        rows += len(df)
    return {"wall_s": time.perf_counter() - t0, "rows": rows, "peak_mb": _peak_mb()}


def task_analyze_frames(a) -> dict:
    from ..api import analyze
    stamps = []
    t0 = time.perf_counter()
    result = analyze(a.atoms, a.contacts, on_frame=lambda f, i: stamps.append(
        time.perf_counter()))
    per = [stamps[0] - t0] + [b - a_ for a_, b in zip(stamps, stamps[1:])]
    out = {"wall_s": time.perf_counter() - t0, "frame_s": per, "frames": len(per),
           "peak_mb": _peak_mb()}
    if result.increments:
        import numpy as np
        out["F"] = result.deformation_gradient.tolist()
        f0, f1 = result.frames[0].cell, result.frames[-1].cell
        out["F_cell"] = (f1 @ np.linalg.inv(f0)).tolist()
    return out


def _ovito_pipeline(atoms: str, cutoff: float):
    from ovito.io import import_file
    from ovito.modifiers import AtomicStrainModifier
    pipeline = import_file(atoms)

    def make_2d(frame, data):
        data.cell_.is2D = True
    pipeline.modifiers.append(make_2d)
    mod = AtomicStrainModifier(cutoff=cutoff, output_deformation_gradients=True,
                               output_strain_tensors=False)
    pipeline.modifiers.append(mod)
    return pipeline


def task_ovito(a) -> dict:
    import os
    if a.threads:
        os.environ["OVITO_THREAD_COUNT"] = str(a.threads)
    t0 = time.perf_counter()
    import ovito
    pipeline = _ovito_pipeline(a.atoms, a.cutoff)
    n_frames = pipeline.source.num_frames
    t1 = time.perf_counter()
    per = []
    for k in range(n_frames):
        s = time.perf_counter()
        data = pipeline.compute(k)
        _ = data.particles["Deformation Gradient"][...].sum()
        per.append(time.perf_counter() - s)
    return {"version": ovito.version_string, "frames": n_frames, "frame_s": per,
            "setup_s": t1 - t0, "wall_s": time.perf_counter() - t0,
            "threads": a.threads or os.cpu_count(), "peak_mb": _peak_mb()}


def task_ovito_strain(a) -> dict:
    import numpy as np
    pipeline = _ovito_pipeline(a.atoms, a.cutoff)
    last = pipeline.source.num_frames - 1
    data = pipeline.compute(last)
    F = np.asarray(data.particles["Deformation Gradient"][...])  # XX YX ZX XY YY ZY XZ YZ ZZ
    F2 = np.array([[F[:, 0].mean(), F[:, 3].mean()], [F[:, 1].mean(), F[:, 4].mean()]])
    invalid = 0
    if "Selection" in data.particles:
        invalid = int(np.count_nonzero(data.particles["Selection"][...]))
    return {"F": F2.tolist(), "invalid": invalid, "frames": last + 1}


def task_parallel_costs(a) -> dict:
    """Per-frame costs of the parallel analysis (the inputs of the efficiency estimate):
    indexing, reading (parse + validate), the network alone, the whole serial analysis, the
    parent's read of a stream (header checks, rows not parsed), gunzip, and the hand-over
    (pickling a chunk's result back, and a stream chunk's bytes out)."""
    import gzip
    import itertools
    import pickle

    import numpy as np
    from ..network import ContactNetwork
    from ..parallel import Settings, chunk_jobs, make_plan, run_job
    from ..readers import index_frames, read_snapshots, split_frames
    from ..trajectory import Trajectory
    k = a.sample
    out = {"sample_frames": k}
    t0 = time.perf_counter()
    ia = index_frames(a.atoms, "ATOMS")
    index_frames(a.contacts, "ENTRIES")
    out["index_s"] = time.perf_counter() - t0
    out["frames"] = len(ia)
    out["index_per_frame_s"] = out["index_s"] / len(ia)
    sizes = [ia[i + 1].start.offset - ia[i].start.offset for i in range(min(k, len(ia) - 1))]
    ic = index_frames(a.contacts, "ENTRIES")
    sizes_c = [ic[i + 1].start.offset - ic[i].start.offset for i in range(min(k, len(ic) - 1))]
    out["bytes_per_frame"] = float(np.mean(sizes) + np.mean(sizes_c))
    read = net = 0.0
    c0 = time.process_time()
    t0 = time.perf_counter()
    for snap in itertools.islice(read_snapshots(a.atoms, a.contacts), k):
        t1 = time.perf_counter()
        read += t1 - t0
        ContactNetwork().compute(snap)
        t0 = time.perf_counter()
        net += t0 - t1
    out["read_per_frame_s"] = read / k
    out["network_per_frame_s"] = net / k
    t0, c0 = time.perf_counter(), time.process_time()
    Trajectory(progress=False).compute(itertools.islice(read_snapshots(a.atoms, a.contacts), k))
    out["serial_per_frame_s"] = (time.perf_counter() - t0) / k
    out["serial_cpu_per_frame_s"] = (time.process_time() - c0) / k
    t0 = time.perf_counter()
    blobs = []
    for (_, fa), (_, fc) in itertools.islice(zip(split_frames(a.atoms, "ATOMS"),
                                                 split_frames(a.contacts, "ENTRIES")), k):
        blobs.append(fa.data + fc.data)
    out["split_per_frame_s"] = (time.perf_counter() - t0) / k
    packed = gzip.compress(blobs[0], compresslevel=6)
    t0 = time.perf_counter()
    gzip.decompress(packed)
    out["gunzip_per_frame_s"] = time.perf_counter() - t0
    # the hand-over: one chunk of k increments through pickle, both ways
    plan = make_plan(a.atoms, a.contacts)
    job = next(chunk_jobs(plan, Settings(), k))
    res = run_job(job)
    t0 = time.perf_counter()
    blob = pickle.dumps(res)
    pickle.loads(blob)
    pickle.loads(pickle.dumps(job))
    out["result_bytes_per_frame"] = len(blob) / len(res.frames)
    out["handback_per_frame_s"] = (time.perf_counter() - t0) / len(res.frames)
    t0 = time.perf_counter()
    pickle.loads(pickle.dumps(blobs[0], protocol=5))
    out["stream_handout_per_frame_s"] = time.perf_counter() - t0
    out["peak_mb"] = _peak_mb()
    return out


TASKS = {"make-scene": task_make_scene, "snapshot": task_snapshot, "reference": task_reference,
         "pandas": task_pandas, "analyze-frames": task_analyze_frames, "ovito": task_ovito,
         "ovito-strain": task_ovito_strain, "parallel-costs": task_parallel_costs}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m dem_strain.bench.tasks")
    p.add_argument("task", choices=sorted(TASKS))
    p.add_argument("--kind", default="lattice")
    p.add_argument("--n", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--atoms")
    p.add_argument("--contacts")
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--cutoff", type=float, default=1.5)
    p.add_argument("--sample", type=int, default=8)
    # 9: four frames from scratch and four reusing the frame before after the first, so
    # that each median is of four (the host's slow moments last a frame or two)
    p.add_argument("--frames", type=int, default=9,
                   help="snapshot: frames analysed (the first, then the steady ones)")
    a = p.parse_args(argv)
    print(strict_json(TASKS[a.task](a), indent=None), end="")
    return 0


__all__ = ["task_make_scene", "task_snapshot", "task_reference", "task_pandas",
           "task_analyze_frames", "task_ovito", "task_ovito_strain", "TASKS", "main"]


if __name__ == "__main__":
    sys.exit(main())
