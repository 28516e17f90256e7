"""The benchmark suite: every figure of docs/benchmarks.md from one run.

Each measurement runs in a fresh child process (``python -m dem_strain.bench.tasks ...``,
``dem-strain analyze ...``, ``mpiexec -n R python -m dem_strain.bench.insitu ...``) so its
peak memory is its own (``os.wait4`` gives the child's peak RSS, like ``/usr/bin/time -v``).
Timings are medians of ``repeat`` runs (3 by default); the machine may be shared, so process
CPU time is recorded beside wall time.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path
from statistics import median
from typing import Callable

import numpy as np

from . import SECTIONS
from .scenes import cache_dir

PY = sys.executable
BIN = Path(sys.executable).parent
ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


class ChildError(RuntimeError):
    pass


def child(cmd: list[str], env: dict | None = None, timeout: float = 3600.0,
          cwd: str | None = None) -> dict:
    """Run ``cmd``; its last stdout line as JSON (if any), wall time and peak RSS (MB)."""
    full_env = dict(os.environ)
    full_env.update(ONE_THREAD)
    if env:
        full_env.update(env)
    steal0 = steal_seconds()
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=full_env,
                            cwd=cwd, text=True)
    # wait4 gives this child's own rusage (RUSAGE_CHILDREN would mix all children)
    out_chunks, err_chunks = [], []
    import threading

    def pump(stream, sink):
        for line in stream:
            sink.append(line)
    threads = [threading.Thread(target=pump, args=(proc.stdout, out_chunks), daemon=True),
               threading.Thread(target=pump, args=(proc.stderr, err_chunks), daemon=True)]
    for t in threads:
        t.start()
    _, status, ru = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    steal1 = steal_seconds()
    for t in threads:
        t.join(timeout=10)
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise ChildError(f"{' '.join(cmd)} failed ({proc.returncode}): "
                         f"{''.join(err_chunks)[-2000:]}")
    lines = [ln for ln in "".join(out_chunks).splitlines() if ln.strip()]
    data = {}
    if lines:
        try:
            data = json.loads(lines[-1])
        except json.JSONDecodeError:
            data = {"stdout": lines[-1]}
    data["process_wall_s"] = wall
    data["process_cpu_s"] = ru.ru_utime + ru.ru_stime
    data["process_sys_s"] = ru.ru_stime
    data["process_peak_mb"] = ru.ru_maxrss / 1024.0
    data["process_minflt"] = ru.ru_minflt
    data["load_1min_at_end"] = os.getloadavg()[0]
    if steal0 is not None and steal1 is not None:
        data["process_steal_s"] = steal1 - steal0
    return data


def steal_seconds() -> float | None:
    """CPU seconds the hypervisor took from this VM so far, all cores summed (the steal
    column of /proc/stat's cpu line); None where there is no such file."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


REPORTED_KIB = "/sys/module/page_reporting/parameters/reported_kib"


def reported_to_host_mb() -> float | None:
    """MB of freed memory this VM has handed back to the host so far (free page reporting,
    virtio-balloon: the host drops those pages, and the guest's next first touch of them
    makes the host back them again); None where the kernel has no page reporting."""
    try:
        with open(REPORTED_KIB) as f:
            return int(f.read()) / 1024.0
    except (OSError, ValueError):
        return None


# Iterations of host_probe_s's loop: ~0.1 s on this machine at its usual speed.
PROBE_LOOPS = 2_000_000


def host_probe_s() -> float:
    """Seconds of a fixed pure-Python loop (no memory traffic, no system call): the speed
    the host gives this VM's CPU at the moment, to read a spread of timed runs against."""
    t = time.perf_counter()
    total = 0
    for i in range(PROBE_LOOPS):
        total += i
    return time.perf_counter() - t


def task(*args: str, env: dict | None = None) -> dict:
    return child([PY, "-m", "dem_strain.bench.tasks", *args], env=env)


def repeated(fn: Callable[[], dict], repeat: int) -> dict:
    """Run ``fn`` ``repeat`` times; medians of every numeric field, and all the runs."""
    return summarized([fn() for _ in range(repeat)])


def summarized(runs: list[dict]) -> dict:
    """Medians of every numeric field of ``runs``, and the list of each run's times."""
    med = {}
    for key, val in runs[0].items():
        if isinstance(val, (int, float)) and not isinstance(val, bool):
            med[key] = median(r[key] for r in runs)
        elif isinstance(val, dict) and all(isinstance(v, (int, float)) for v in val.values()):
            med[key] = {k: median(r[key][k] for r in runs) for k in val}
        else:
            med[key] = val
    med["runs"] = len(runs)
    med["all_wall_s"] = [r.get("wall_s", r.get("process_wall_s")) for r in runs]
    for key in ("process_wall_s", "process_cpu_s", "process_sys_s", "process_minflt",
                "process_steal_s", "load_1min_at_end"):
        if all(key in r for r in runs):
            med[f"all_{key}"] = [r[key] for r in runs]
    return med


def log(msg: str) -> None:
    print(f"[bench {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------------------
# Machine
# ---------------------------------------------------------------------------------------

def machine() -> dict:
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem_gb = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                mem_gb = int(line.split()[1]) / 1024 ** 2
    except OSError:
        pass
    import pandas
    import scipy
    versions = {"python": platform.python_version(), "numpy": np.__version__,
                "scipy": scipy.__version__, "pandas": pandas.__version__}
    for mod in ("lammps", "mpi4py", "ovito", "networkx", "shapely"):
        try:
            from importlib.metadata import version
            versions[mod] = version(mod)
        except Exception:  # noqa: BLE001
            versions[mod] = None
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    return {"cpu": cpu, "cores": os.cpu_count(), "ram_gb": mem_gb,
            "platform": platform.platform(), "versions": versions, "load_at_start": load,
            "date_utc": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}


# ---------------------------------------------------------------------------------------
# Sections
# ---------------------------------------------------------------------------------------

def bench_scale(sizes, delaunay_sizes, repeat) -> dict:
    out = {"lattice": [], "delaunay": []}
    for kind, ns in (("lattice", sizes), ("delaunay", delaunay_sizes)):
        for n in ns:
            log(f"scale {kind} N={n}")
            try:
                task("make-scene", "--kind", kind, "--n", str(n))
                r = repeated(lambda: task("snapshot", "--kind", kind, "--n", str(n)), repeat)
            except ChildError as exc:
                log(f"scale {kind} N={n} failed: {exc}")
                out.setdefault("errors", []).append({"kind": kind, "n": n,
                                                     "error": str(exc)[-1500:]})
                continue
            out[kind].append(r)
    for kind in ("lattice", "delaunay"):
        pts = [(r["n_particles"], r["cpu_s"]) for r in out[kind] if r["n_particles"] >= 5000]
        if len(pts) >= 2:
            x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
            slope, icpt = np.polyfit(x, y, 1)
            out[f"{kind}_fit"] = {"exponent": float(slope), "prefactor": float(np.exp(icpt)),
                                  "from_n": int(min(p[0] for p in pts))}
    return out


def _write_dumps(snaps, atoms: Path, contacts: Path) -> None:
    from ..writers import write_dump_custom, write_dump_local
    tmp_a, tmp_c = atoms.with_suffix(".tmp"), contacts.with_suffix(".tmp")
    write_dump_custom(tmp_a, snaps)
    write_dump_local(tmp_c, snaps)
    os.replace(tmp_a, atoms)
    os.replace(tmp_c, contacts)


def dump_pair(n: int, frames: int, tag: str = "") -> tuple[Path, Path]:
    """Dump files of the lattice scene of ``n`` disks: ``frames`` frames, each deformed a
    little more (simple shear + compression plus non-affine noise), cached."""
    from ..scenes import deformed
    from .scenes import scene
    d = cache_dir()
    atoms = d / f"atoms-{n}-{frames}{tag}.dump"
    contacts = d / f"contacts-{n}-{frames}{tag}.dump"
    if atoms.exists() and contacts.exists():
        return atoms, contacts
    ref = scene("lattice", n)
    snaps = [ref] + [deformed(ref, [[-5e-4 * k, 1e-3 * k], [0.0, -5e-4 * k]], 0.01,
                              seed=k, image_flags=False) for k in range(1, frames)]
    snaps = [type(s)(cell=s.cell, ids=s.ids, positions=s.positions, contacts=s.contacts,
                     radii=s.radii, image=s.image, timestep=100 * k)
             for k, s in enumerate(snaps)]
    _write_dumps(snaps, atoms, contacts)
    return atoms, contacts


def scene_dumps(kind: str, n: int) -> tuple[Path, Path]:
    """A one-frame dump pair of scene ``kind`` (``lattice``: :func:`dump_pair`; ``delaunay``:
    the periodic Delaunay network of random points, contacts id1 id2 fx fy dx dy), cached."""
    if kind == "lattice":
        return dump_pair(n, 1)
    from .scenes import scene
    d = cache_dir()
    atoms, contacts = d / f"atoms-{kind}-{n}.dump", d / f"contacts-{kind}-{n}.dump"
    if not (atoms.exists() and contacts.exists()):
        _write_dumps([scene(kind, n)], atoms, contacts)
    return atoms, contacts


# the baseline: a plain script that imports pandas only (not dem_strain), one-space separator
PANDAS_SCRIPT = """\
import json, sys, time
t0 = time.perf_counter()
import pandas as pd
t1 = time.perf_counter()
rows = 0
for path in sys.argv[1:3]:
    rows += len(pd.read_csv(path, sep=" ", skiprows=9, header=None))
t2 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "wall_s": t2 - t1, "rows": rows}, allow_nan=False))
"""

# OVITO as a whole process: its dump reader (particles only) and the atomic strain
OVITO_SCRIPT = """\
import json, sys
from ovito.io import import_file
from ovito.modifiers import AtomicStrainModifier
pipeline = import_file(sys.argv[1])
def make_2d(frame, data):
    data.cell_.is2D = True
pipeline.modifiers.append(make_2d)
pipeline.modifiers.append(AtomicStrainModifier(cutoff=float(sys.argv[2])))
data = pipeline.compute()
print(json.dumps({"n": int(data.particles.count)}))
"""

API_SCRIPT = """\
import json, sys, time
t0 = time.perf_counter()
from dem_strain import analyze
t1 = time.perf_counter()
result = analyze(sys.argv[1], sys.argv[2])
from dem_strain.reports import strict_json
with open(sys.argv[3], "w") as fh:
    fh.write(strict_json(result.as_dict()))
t2 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "wall_s": t2 - t1}, allow_nan=False))
"""


def _has_ovito() -> bool:
    try:
        import ovito  # noqa: F401
    except Exception:  # noqa: BLE001
        return False
    return True


def bench_files(n, repeat, steady_runs=10, cutoff=1.5) -> dict:
    """Whole processes on one-frame dumps of each scene: ``dem-strain analyze`` (run
    ``steady_runs`` times: median and spread), the plain pandas parse of both files (the
    fastest of ``repeat`` runs is the baseline) and OVITO's reader + atomic strain."""
    out = {"n": n, "steady_runs": steady_runs, "scenes": {}}
    ovito = _has_ovito()
    for kind in ("lattice", "delaunay"):
        log(f"files: {kind}, {n} disks")
        atoms, contacts = scene_dumps(kind, n)
        out_json = cache_dir() / f"analyze-out-{kind}.json"
        run_analyze = lambda: child([str(BIN / "dem-strain"), "--quiet", "analyze",  # noqa: E731
                                     "--atoms", str(atoms), "--contacts", str(contacts),
                                     "--json", str(out_json)])
        # one run first, not counted (as hyperfine's --warmup): the first process after the
        # previous section pays for the page cache and the system's memory bookkeeping it
        # left, which is the machine's state, not the command's steadiness
        warmup = run_analyze()
        probes, reported = [], []
        last = reported_to_host_mb()

        def probed_analyze():
            nonlocal last
            probes.append(host_probe_s())  # the host's CPU speed just before the run
            run = run_analyze()
            # memory handed back to the host between the end of the run before and the end
            # of this one: the window in which this run's fresh pages may be ones the host
            # must back again
            now = reported_to_host_mb()
            if now is not None and last is not None:
                reported.append(now - last)
            last = now
            return run
        analyze = repeated(probed_analyze, steady_runs)
        analyze["warmup_wall_s"] = warmup["process_wall_s"]
        analyze["all_host_probe_s"] = probes
        if len(reported) == steady_runs:
            analyze["all_reported_to_host_mb"] = reported
        pandas_ = repeated(lambda: child([PY, "-c", PANDAS_SCRIPT, str(atoms),
                                          str(contacts)]), repeat)
        api = repeated(lambda: child([PY, "-c", API_SCRIPT, str(atoms), str(contacts),
                                      str(out_json)]), repeat)
        frame = json.loads(out_json.read_text())["frames"][0]
        walls = analyze["all_process_wall_s"]
        fastest = min(pandas_["all_process_wall_s"])
        rec = {"n_particles": frame["n_particles"], "n_contacts": frame["n_contacts"],
               "files": {"atoms_mb": atoms.stat().st_size / 1e6,
                         "contacts_mb": contacts.stat().st_size / 1e6},
               "analyze_process": analyze, "pandas_process": pandas_, "api_process": api,
               "pandas_fastest_s": fastest,
               "pandas_fastest_cpu_s": min(pandas_["all_process_cpu_s"]),
               "ratio_pandas": analyze["process_wall_s"] / fastest,
               "ratio_pandas_cpu": analyze["process_cpu_s"] / min(pandas_["all_process_cpu_s"]),
               "steady": max(walls) / median(walls),
               # the same of the process CPU time, which a busy machine inflates less
               "steady_cpu": max(analyze["all_process_cpu_s"])
               / median(analyze["all_process_cpu_s"]),
               # the fixed loop timed before each run: the host's own spread, and its time
               # before the slowest run against its median
               "steady_host": max(probes) / median(probes),
               "host_at_slowest": probes[max(range(len(walls)), key=walls.__getitem__)]
               / median(probes)}
        if ovito:
            try:
                ov = repeated(lambda: child([PY, "-c", OVITO_SCRIPT, str(atoms), str(cutoff)]),
                              repeat)
                rec["ovito_process"] = ov
                rec["ratio_ovito"] = analyze["process_wall_s"] / ov["process_wall_s"]
            except ChildError as exc:
                rec["ovito_why"] = str(exc)[-500:]
        out["scenes"][kind] = rec
    return out


def bench_ovito(n, repeat, cutoff=1.5) -> dict:
    log(f"ovito: {n} disks, 3 frames")
    try:
        import ovito  # noqa: F401
    except Exception as exc:  # noqa: BLE001
        return {"available": False, "why": f"import ovito failed: {exc!r}"}
    atoms, contacts = dump_pair(n, 3)
    ours = repeated(lambda: task("analyze-frames", "--atoms", str(atoms), "--contacts",
                                 str(contacts)), repeat)
    try:
        ov = repeated(lambda: task("ovito", "--atoms", str(atoms), "--cutoff", str(cutoff)),
                      repeat)
        ov1 = repeated(lambda: task("ovito", "--atoms", str(atoms), "--cutoff", str(cutoff),
                                    "--threads", "1"), repeat)
    except ChildError as exc:
        return {"available": False, "why": str(exc)[-1500:]}
    # steady per-frame cost: the last frame (reader warm, OVITO's reference frame cached)
    ours_frame = median(r for r in [ours["frame_s"][-1]])
    res = {"available": True, "version": ov.get("version"), "cutoff": cutoff,
           "ours": ours, "ovito": ov, "ovito_1thread": ov1,
           "ours_frame_s": ours["frame_s"][-1], "ovito_frame_s": ov["frame_s"][-1],
           "ovito_1thread_frame_s": ov1["frame_s"][-1]}
    res["ratio"] = ours_frame / res["ovito_frame_s"]
    res["ratio_1thread"] = ours_frame / res["ovito_1thread_frame_s"]
    return res


def bench_reference(sizes, repeat_small) -> list:
    out = []
    for n in sizes:
        rep = repeat_small if n <= 20000 else 1
        log(f"reference N={n} (x{rep})")
        task("make-scene", "--kind", "lattice", "--n", str(n))
        r = repeated(lambda: task("reference", "--kind", "lattice", "--n", str(n)), rep)
        r["speedup"] = r["reference_s"] / r["fast_s"]
        out.append(r)
    return out


def bench_streaming(n, frame_counts) -> list:
    out = []
    for k in frame_counts:
        log(f"streaming: {k} frames of {n} disks")
        atoms, contacts = dump_pair(n, k, tag="-stream")
        r = child([str(BIN / "dem-strain"), "--quiet", "analyze", "--atoms", str(atoms),
                   "--contacts", str(contacts), "--json", str(cache_dir() / "stream.json")])
        out.append({"frames": k, "peak_mb": r["process_peak_mb"],
                    "wall_s": r["process_wall_s"],
                    "file_mb": (atoms.stat().st_size + contacts.stat().st_size) / 1e6})
    return out


def _insitu(restart, steps, every, ranks=1, dump_every=None, dump_dir=None,
            worker=False, extract_only=False, fixes_only=False) -> dict:
    cmd = [PY, "-m", "dem_strain.bench.insitu", "--restart", str(restart), "--steps",
           str(steps), "--every", str(every)]
    if worker:
        cmd.append("--worker")
    if extract_only:
        cmd.append("--extract-only")
    if fixes_only:
        cmd.append("--fixes-only")
    if dump_every:
        cmd += ["--dump-every", str(dump_every), "--dump-dir", str(dump_dir)]
    if ranks < 0 or ranks > 1:  # negative: under mpiexec even for one rank
        cmd = [str(BIN / "mpiexec"), "-n", str(abs(ranks))] + cmd
    out = child(cmd)
    if out.get("ranks") != abs(ranks):
        raise ChildError(f"asked for {abs(ranks)} MPI ranks, LAMMPS ran on {out.get('ranks')}")
    return out


# Extra rounds of the bare run and the target's callback run in the in-situ section.
INSITU_EXTRA_ROUNDS = 2
# The in-situ target in one process: this many callback segments of this many steps, each
# between two bare ones (bench.insitu.alternate), and as many with pair/local in a second
# thread (LammpsRun(overlap=True)), with the frames alone and with the network in a second
# thread (InSituTrajectory(threads=2)) between them.
INSITU_SEGMENTS, INSITU_SEGMENT_STEPS = 5, 500


def bench_lammps(n, steps, everies, repeat, mpi_every, strain_steps, strain_dump) -> dict:
    log(f"lammps: preparing {n} disks (cached)")
    r = child([PY, "-m", "dem_strain.bench.insitu", "--prepare", str(n)])
    restart = r["restart"]
    res = {"n": n, "steps": steps, "restart": Path(restart).name}
    e = mpi_every
    # every k in the callback; the callback's fixes alone (an empty callback); the callback
    # mode's extraction alone; the worker mode (LammpsRun.run(..., worker=...)), with the
    # analysis and with the hand-over alone
    modes = {"0": (0, {})}
    modes.update({str(k): (k, {}) for k in everies})
    modes.update({f"{e}-fixes": (e, {"fixes_only": True}),
                  f"{e}-extract": (e, {"extract_only": True}),
                  f"{e}-worker": (e, {"worker": True}),
                  f"{e}-worker-extract": (e, {"worker": True, "extract_only": True})})
    # Interleaved: round after round, each mode once, so a drift of the machine between
    # minutes (+-30 % on the VMs this was measured on) falls on every mode alike; the bare
    # run and the callback every mpi_every steps (the target) get INSITU_EXTRA_ROUNDS more.
    # The overhead of a mode is the median over the rounds of its wall time over the bare
    # run's of the same round.
    runs = {key: [] for key in modes}
    for rnd in range(repeat + INSITU_EXTRA_ROUNDS):
        for key, (k, kw) in modes.items():
            if rnd >= repeat and key not in ("0", str(e)):
                continue
            log(f"in-situ round {rnd + 1}: every {k or 'bare'}"
                f"{' ' + key.split('-', 1)[1] if '-' in key else ''}")
            runs[key].append(_insitu(restart, steps, k, **kw))
    insitu = {key: summarized(r) for key, r in runs.items()}
    bare_runs = runs["0"]
    for key in modes:
        if key == "0":
            continue
        pairs = list(zip(runs[key], bare_runs))
        insitu[key]["overhead"] = median(a["wall_s"] / b["wall_s"] for a, b in pairs) - 1.0
        insitu[key]["cpu_overhead"] = median(a["cpu_s"] / b["cpu_s"] for a, b in pairs) - 1.0
        insitu[key]["all_overhead"] = [a["wall_s"] / b["wall_s"] - 1.0 for a, b in pairs]
        insitu[key]["analysis_per_frame_s"] = insitu[key]["analysis_s"] / \
            max(insitu[key]["frames"], 1)
    res["insitu"] = insitu
    # the same target measured in one process: callback segments between bare ones
    log(f"in-situ every {e}: {INSITU_SEGMENTS} segments of {INSITU_SEGMENT_STEPS} steps "
        "between bare ones, one process")
    res["insitu_alternating"] = child(
        [PY, "-m", "dem_strain.bench.insitu", "--restart", str(restart), "--steps",
         str(INSITU_SEGMENT_STEPS), "--every", str(e), "--alternate", str(INSITU_SEGMENTS),
         "--overlap-too", "--extract-too", "--two-threads-too"])
    # MPI
    mpi = {"available": shutil.which("mpiexec", path=str(BIN)) is not None}
    try:
        import mpi4py  # noqa: F401
        mpi["mpi4py"] = True
    except ImportError:
        mpi["mpi4py"] = False
    if mpi["available"] and mpi["mpi4py"]:
        for ranks in (1, 2):
            for key, k, kw in ((f"{ranks}-0", 0, {}), (f"{ranks}-{e}", e, {}),
                               (f"{ranks}-{e}-worker", e, {"worker": True})):
                log(f"mpi ranks={ranks} every={k or 'bare'}{' worker' if kw else ''}")
                mpi[key] = repeated(lambda: _insitu(restart, steps, k, ranks=-ranks, **kw),
                                    repeat)
        mpi["speedup_bare"] = mpi["1-0"]["wall_s"] / mpi["2-0"]["wall_s"]
        mpi["speedup_insitu"] = mpi[f"1-{e}"]["wall_s"] / mpi[f"2-{e}"]["wall_s"]
        mpi["speedup_worker"] = mpi[f"1-{e}-worker"]["wall_s"] / mpi[f"2-{e}-worker"]["wall_s"]
        # the worker mode at 2 ranks against the serial callback mode: what a user gains
        mpi["speedup_worker_vs_serial_callback"] = \
            mpi[f"1-{e}"]["wall_s"] / mpi[f"2-{e}-worker"]["wall_s"]
        a, b = mpi[f"1-{e}"], mpi[f"2-{e}"]
        mpi["same_state_stress_diff"] = float(np.abs(np.subtract(a["first"]["stress"],
                                                                 b["first"]["stress"])).max())
        mpi["same_state_stress_scale"] = float(np.abs(a["first"]["stress"]).max())
        mpi["first_increment_diff"] = float(np.abs(np.subtract(a["first_increment"],
                                                               b["first_increment"])).max())
        mpi["first_increment_scale"] = float(np.abs(a["first_increment"]).max())
        mpi["F_diff"] = float(np.abs(np.subtract(a["F"], b["F"])).max())
        w = mpi[f"2-{e}-worker"]
        mpi["worker_same_state_stress_diff"] = float(np.abs(np.subtract(
            a["first"]["stress"], w["first"]["stress"])).max())
        mpi["worker_F_diff"] = float(np.abs(np.subtract(a["F"], w["F"])).max())
        mpi["every"] = e
    res["mpi"] = mpi
    # A deforming LAMMPS run with dumps: the error of each method's average F
    log("deforming run with dumps (ours vs OVITO accuracy)")
    ddir = cache_dir() / f"shear-{n}-{strain_steps}-{strain_dump}"
    if not (ddir / "atoms.dump").exists():
        _insitu(restart, strain_steps, 0, dump_every=strain_dump, dump_dir=ddir)
    ours = task("analyze-frames", "--atoms", str(ddir / "atoms.dump"), "--contacts",
                str(ddir / "contacts.dump"))
    F_cell = np.array(ours["F_cell"])
    acc = {"frames": ours["frames"], "steps": strain_steps, "dump_every": strain_dump,
           "F_cell": F_cell.tolist(), "ours_F": ours["F"],
           "ours_error": float(np.abs(np.array(ours["F"]) - F_cell).max())}
    try:
        ov = task("ovito-strain", "--atoms", str(ddir / "atoms.dump"), "--cutoff", "1.5")
        acc.update(ovito_F=ov["F"], ovito_invalid=ov["invalid"],
                   ovito_error=float(np.abs(np.array(ov["F"]) - F_cell).max()))
    except (ChildError, KeyError) as exc:
        acc["ovito_error"] = None
        acc["ovito_why"] = str(exc)[-800:]
    res["accuracy"] = acc
    return res


def bench_parallel(n, frames, repeat) -> dict:
    """``dem-strain analyze`` of one multi-frame dump pair on every backend, whole process:
    serial, 1 and 2 worker processes, a 2-worker Dask LocalCluster, ``mpiexec -n 1/2``;
    each output checked against the serial JSON (frames, increments, total) bit for bit;
    then the per-frame costs behind the paper estimate at 16 and 64 workers."""
    log(f"parallel: writing/reading the {frames}-frame dump pair of {n} disks (cached)")
    atoms, contacts = dump_pair(n, frames)
    out = cache_dir() / "parallel-out.json"
    base = [str(BIN / "dem-strain"), "--quiet", "analyze", "--atoms", str(atoms),
            "--contacts", str(contacts), "--json", str(out)]
    mpiexec = str(BIN / "mpiexec")
    variants = {
        "serial": (base, 1),
        "processes-1": (base + ["--backend", "multiprocessing", "--workers", "1"], 1),
        "processes-2": (base + ["--workers", "2"], 2),
        "dask-2": (base + ["--backend", "dask", "--workers", "2"], 2),
        "mpi-1": ([mpiexec, "-n", "1"] + base + ["--backend", "mpi"], 1),
        "mpi-2": ([mpiexec, "-n", "2"] + base + ["--backend", "mpi"], 2),
    }
    res: dict = {"n": n, "frames": frames, "load_at_start": os.getloadavg(),
                 "files_mb": (atoms.stat().st_size + contacts.stat().st_size) / 1e6}
    keys = ("frames", "increments", "total")
    ref: dict | None = None
    runs: dict = {name: [] for name in variants}
    same: dict = {name: [] for name in variants}
    loads: dict = {name: [] for name in variants}
    failed: dict = {}

    def once(name: str) -> None:
        nonlocal ref
        cmd, _ = variants[name]
        if out.exists():
            out.unlink()
        loads[name].append(os.getloadavg()[0])
        r = child(cmd)
        d = json.loads(out.read_text())
        r["internal_wall_s"] = d["wall_time_s"]
        # the pool's start (processes forked, a LocalCluster started) and the index
        r.update({k: v for k, v in (d.get("parallel") or {}).items()
                  if k in ("start_s", "plan_s") and v is not None})
        if ref is None:
            ref = {k: d[k] for k in keys}
        else:
            same[name].append(all(d[k] == ref[k] for k in keys))
        runs[name].append(r)

    # Interleaved (serial, then each backend, repeated): this machine's speed drifts by
    # 30 % over minutes (other tenants of the host), and a drift must not fall on one
    # variant's runs alone.
    for rep in range(repeat):
        for name in variants:
            if name in failed:
                continue
            log(f"parallel: {name} (run {rep + 1} of {repeat})")
            try:
                once(name)
            except ChildError as exc:
                log(f"parallel {name} failed: {exc}")
                failed[name] = str(exc)[-1500:]
    for name, (cmd, workers) in variants.items():
        if name in failed:
            res[name] = {"error": failed[name], "workers": workers}
            continue
        r = summarized(runs[name])
        r.update(workers=workers, same_as_serial=all(same[name]) if same[name] else None,
                 load_1min=loads[name])
        res[name] = r
    # each run against the serial run just before it: the speed-up net of the drift
    serial_runs = runs.get("serial", [])
    for name in variants:
        if name != "serial" and name not in failed and len(runs[name]) == len(serial_runs):
            res[name]["paired_speedups"] = [a["process_wall_s"] / b["process_wall_s"]
                                            for a, b in zip(serial_runs, runs[name])]
    serial = res.get("serial", {})
    t1, c1 = serial.get("process_wall_s"), serial.get("process_cpu_s")
    for name, r in res.items():
        if not isinstance(r, dict) or "process_wall_s" not in r or t1 is None:
            continue
        p = r["workers"]
        r["speedup"] = t1 / r["process_wall_s"]
        r["efficiency"] = r["speedup"] / p
        # the extra core-seconds per frame against the serial run: wall x workers, and CPU
        r["overhead_per_frame_s"] = (p * r["process_wall_s"] - t1) / frames
        r["cpu_overhead_per_frame_s"] = (r["process_cpu_s"] - c1) / frames
        if r.get("start_s"):
            r["speedup_after_start"] = t1 / (r["process_wall_s"] - r["start_s"])
    log("parallel: per-frame costs")
    try:
        res["costs"] = task("parallel-costs", "--atoms", str(atoms), "--contacts",
                            str(contacts), "--sample", "8")
        res["estimate"] = parallel_estimate(res)
    except ChildError as exc:
        res["costs"] = {"error": str(exc)[-1500:]}
    res["load_at_end"] = os.getloadavg()
    return res


def parallel_estimate(res: dict, frame_counts=(96, 1000), workers=(1, 2, 4, 16, 64),
                      bandwidths_gb_s=(1.0, 3.0)) -> dict:
    """Speed-up and efficiency at p workers from the measured per-frame costs.

    Serial: T1 = fixed + F t, with t the serial time per frame (read r + compute) and fixed
    the measured rest of the process (start, imports, JSON). Parallel: the parent's part
    stays serial (fixed, pool start, index and hand-back per frame), the chunks run in
    rounds of p: T(p) = fixed + start + F (index + back) + rounds (c t + r + n), with c
    the chunk size of dem_strain.parallel, rounds = ceil(chunks / p) and r + n the read and
    network of the one frame a chunk shares with the previous one. Bounds: a file system
    of B bytes/s serves at most B / bytes-per-frame frames per second; a gzipped or piped
    dump is read by the parent alone, at (split + gunzip + hand-out) per frame.
    """
    from math import ceil

    from ..parallel import chunk_size_for
    c = res["costs"]
    t = c["serial_per_frame_s"]
    r, n_net = c["read_per_frame_s"], c["network_per_frame_s"]
    frames = res["frames"]
    fixed = max(0.0, res["serial"]["process_wall_s"] - frames * t)
    start = (res.get("processes-2") or {}).get("start_s") or 0.0
    parent = c["index_per_frame_s"] + c["handback_per_frame_s"]
    rows = []
    for F in frame_counts:
        T1 = fixed + F * t
        for p in workers:
            size = chunk_size_for(F, p)
            chunks = ceil((F - 1) / size)
            rounds = ceil(chunks / p)
            T = fixed + start + F * parent + rounds * (size * t + r + n_net)
            rows.append({"frames": F, "workers": p, "chunk": size, "time_s": T,
                         "speedup": T1 / T, "efficiency": T1 / T / p})
    b = c["bytes_per_frame"]
    stream = c["split_per_frame_s"] + c["gunzip_per_frame_s"] + c["stream_handout_per_frame_s"]
    return {"serial_per_frame_s": t, "fixed_s": fixed, "pool_start_s": start,
            "parent_per_frame_s": parent, "rows": rows,
            "file_system_bound_workers": {str(bw): bw * 1e9 * t / b for bw in bandwidths_gb_s},
            "stream_bound_workers": t / stream, "stream_parent_per_frame_s": stream,
            "amdahl_limit": (fixed + frame_counts[-1] * t) /
            (fixed + start + frame_counts[-1] * parent)}


# ---------------------------------------------------------------------------------------
# Everything
# ---------------------------------------------------------------------------------------

FULL = dict(sizes=[1000, 3000, 10000, 30000, 100000, 300000, 1000000],
            delaunay_sizes=[1000, 10000, 100000], repeat=3, files_n=200000,
            reference_sizes=[10000, 100000], stream_n=20000, stream_frames=[2, 8, 32],
            lammps_n=10000, lammps_steps=1000, everies=[100, 10, 1], mpi_every=10,
            strain_steps=2000, strain_dump=200, parallel_n=20000, parallel_frames=96,
            parallel_repeat=5)
QUICK = dict(sizes=[1000, 10000, 100000], delaunay_sizes=[1000, 10000], repeat=3,
             files_n=20000, reference_sizes=[3000], stream_n=5000, stream_frames=[2, 8],
             lammps_n=1000, lammps_steps=200, everies=[100, 10, 1], mpi_every=10,
             strain_steps=400, strain_dump=100, parallel_n=5000, parallel_frames=24,
             parallel_repeat=2)


def compile_package() -> int:
    """Byte-compile dem_strain's modules before any whole-process timing, as ``pip install``
    does for the packages we are timed against: with an editable install under
    ``PYTHONDONTWRITEBYTECODE`` (set on the machines this was measured on) every child would
    otherwise compile each changed module afresh (~0.27 s per process, measured). Returns
    the number of modules, compiled now or already up to date."""
    import compileall
    import py_compile
    root = Path(__file__).resolve().parents[1]
    n = sum(1 for _ in root.rglob("*.py"))
    compileall.compile_dir(str(root), quiet=1, force=False,
                           invalidation_mode=py_compile.PycInvalidationMode.TIMESTAMP)
    return n


def run_all(quick: bool = False, sections=SECTIONS, previous: dict | None = None) -> dict:
    p = QUICK if quick else FULL
    results = dict(previous or {})
    results["compiled_modules"] = compile_package()
    results["machine"] = machine()
    results["quick"] = quick
    results["params"] = p
    t0 = time.perf_counter()
    steps = {
        "scale": lambda: bench_scale(p["sizes"], p["delaunay_sizes"], p["repeat"]),
        "files": lambda: bench_files(p["files_n"], p["repeat"]),
        "ovito": lambda: bench_ovito(p["files_n"], p["repeat"]),
        "reference": lambda: bench_reference(p["reference_sizes"], p["repeat"]),
        "streaming": lambda: bench_streaming(p["stream_n"], p["stream_frames"]),
        "lammps": lambda: bench_lammps(p["lammps_n"], p["lammps_steps"], p["everies"],
                                       p["repeat"], p["mpi_every"], p["strain_steps"],
                                       p["strain_dump"]),
        "parallel": lambda: bench_parallel(p["parallel_n"], p["parallel_frames"],
                                           p.get("parallel_repeat", p["repeat"])),
    }
    for name in sections:
        try:
            results[name] = steps[name]()
        except ChildError as exc:
            log(f"{name} failed: {exc}")
            results[name] = {"error": str(exc)[-2000:]}
    results["machine"]["load_at_end"] = os.getloadavg()
    results["bench_wall_s"] = time.perf_counter() - t0
    return results


__all__ = ["PY", "BIN", "ONE_THREAD", "ChildError", "child", "task", "repeated", "summarized", "log", "compile_package", "machine",
           "reported_to_host_mb", "scene_dumps", "OVITO_SCRIPT",
           "bench_scale", "dump_pair", "PANDAS_SCRIPT", "API_SCRIPT", "bench_files", "bench_ovito",
           "bench_reference", "bench_streaming", "bench_lammps", "FULL", "QUICK", "SECTIONS",
           "run_all"]
