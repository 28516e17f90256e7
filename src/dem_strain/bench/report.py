"""docs/benchmarks.md and the figures under docs/bench/ from the benchmark JSON."""

from __future__ import annotations

import os
from pathlib import Path
from statistics import median

import numpy as np


def _targets(r: dict) -> list[dict]:
    """Each target: name, measured, limit, met, text."""
    out = []

    def add(name, value, limit, better, unit, note=""):
        if value is None:
            out.append({"target": name, "measured": None, "limit": limit, "met": None,
                        "text": f"not measured{': ' + note if note else ''}"})
            return
        met = value <= limit if better == "<=" else value >= limit
        gap = value / limit if better == "<=" else limit / value
        text = f"{value:.3g}{unit} (limit {better} {limit:g}{unit})"
        if not met:
            text += f", missed by {gap:.2f}x"
        out.append({"target": name, "measured": value, "limit": limit, "met": bool(met),
                    "text": text + (f"; {note}" if note else "")})

    scenes = r.get("files", {}).get("scenes", {})
    for kind, f in scenes.items():
        n = f.get("n_particles", 0)
        if "ratio_ovito" in f:
            add(f"`analyze` / OVITO (reader + atomic strain), whole processes, {n} disks, "
                f"{kind}", f["ratio_ovito"], 1.0, "<=", "x",
                f"{f['analyze_process']['process_wall_s']:.3g} s vs "
                f"{f['ovito_process']['process_wall_s']:.3g} s")
        else:
            add(f"`analyze` / OVITO, whole processes, {kind}", None, 1.0, "<=", "x",
                f.get("ovito_why", "OVITO not installed"))
        add(f"`analyze` / fastest pandas parse `sep=' '` of both files, whole processes, "
            f"{n} disks, {kind}", f.get("ratio_pandas"), 1.5, "<=", "x",
            f"{f['analyze_process']['process_wall_s']:.3g} s vs {f['pandas_fastest_s']:.3g} s;"
            f" CPU {f['ratio_pandas_cpu']:.2f}x" if "ratio_pandas" in f else "")
        add(f"steady: slowest / median of {f['analyze_process']['runs']} `analyze` runs, "
            f"{kind}", f.get("steady"), 1.2, "<=", "x", _steady_note(f))
    if not scenes:
        add("`analyze` / OVITO and / pandas, whole processes", None, 1.0, "<=", "x",
            "section not in this run")
    o = r.get("ovito", {})
    if o.get("available"):
        add("ours / OVITO per frame of a 3-frame trajectory (read + atomic strain), OVITO "
            "default threads", o.get("ratio"), 1.0, "<=", "x",
            f"vs OVITO on one thread {o['ratio_1thread']:.2f}x")
    big = None
    for row in r.get("scale", {}).get("lattice", []):
        if row["n_particles"] >= 900000:
            big = row
    if big:
        parts = big.get("parts_cpu_s", big["parts_s"])
        sys_part = (f"; of the CPU time {big['frame_sys_s']:.2f} s system "
                    f"({big['frame_minor_faults']:.0f} page faults)"
                    if "frame_sys_s" in big else "")
        first = big.get("first_frame")
        sort = big.get("half_edge_argsort_cpu_s")
        sort_part = (f"; one numpy argsort of the frame's {2 * big['n_contacts']:.3g} "
                     f"half-edges by (vertex, angle), in the same process: {sort:.2f} s"
                     if sort else "")
        first_part = (f"; the first frame of the process (fresh memory): CPU "
                      f"{first['cpu_s']:.2f} s, {first['frame_sys_s']:.2f} s of it system "
                      f"({first['frame_minor_faults']:.0f} page faults)" if first else "")
        reuse = big.get("reuse")
        nfr = int(big.get("frames", 5))
        def listed(ks):  # 2 and 4; 2, 4, 6 and 8
            ks = [str(k + 1) for k in ks]
            return " and ".join(ks) if len(ks) < 3 else ", ".join(ks[:-1]) + " and " + ks[-1]
        scratch_list, reuse_list = listed(range(1, nfr, 2)), listed(range(2, nfr, 2))
        scratch_frames = (f" (median of frames {scratch_list} of {nfr})" if reuse else
                          f" (median of frames 2-{nfr})" if first else "")
        add("10^6 disks from memory, one core: CPU time per frame of a trajectory whose "
            "contacts changed since the frame before (the network from scratch)"
            + scratch_frames, big["cpu_s"], 0.5,
            "<=", " s", f"wall {big['wall_s']:.2f} s on the shared machine; "
            + ", ".join(f"{k} {v:.2f} s" for k, v in parts.items()) + sys_part + first_part
            + sort_part)
        if reuse:
            rp = reuse["parts_cpu_s"]
            add("the same, the contacts of the frame before (a slow deformation, frames a "
                "few steps apart: its pruning and rotation system reused, "
                f"`ContactNetwork.compute(like=)`; median of frames {reuse_list})",
                reuse["cpu_s"], 0.5, "<=", " s",
                f"wall {reuse['wall_s']:.2f} s; "
                + ", ".join(f"{k} {v:.2f} s" for k, v in rp.items()))
        add("10^6 disks from memory: peak memory of the process", big["process_peak_mb"] / 1024,
            1.0, "<=", " GB")
    else:
        add("10^6 disks from memory", None, 0.5, "<=", " s", "size not in this run")
    ref = [x for x in r.get("reference", []) if x.get("n_particles", 0) >= 90000]
    add("fast / reference speed-up at 10^5", ref[0]["speedup"] if ref else None, 50.0, ">=",
        "x")
    lam = r.get("lammps", {})
    ins = lam.get("insitu", {})
    alt = lam.get("insitu_alternating", {})
    if "overhead" in alt:
        add("in-situ analysis every 10 steps, 10^4 disks: added wall time (in the callback), "
            f"one process, {alt['segments']} segments of {alt['steps']} steps each between "
            "two bare ones", 100 * alt["overhead"], 30.0, "<=", " %", _alternating_note(alt))
    if "two_overhead" in alt:
        add("the same, the network in a second thread beside the increment and the stresses "
            "(InSituTrajectory(threads=2)), its segments between the others",
            100 * alt["two_overhead"], 30.0, "<=", " %", _alternating_note(alt, "two_"))
    if "overlap_overhead" in alt:
        add("the same, pair/local in a second thread while the network is built "
            "(LammpsRun(overlap=True)), its segments between the others",
            100 * alt["overlap_overhead"], 30.0, "<=", " %", _alternating_note(alt, "overlap_"))
    add("in-situ analysis every 10 steps, 10^4 disks: added wall time (in the callback), "
        "separate runs, interleaved",
        100 * ins["10"]["overhead"] if "10" in ins else None, 30.0, "<=", " %",
        _insitu_note(ins))
    if "10-worker" in ins:
        add("the same, analysis in the runner's worker process (run(..., worker=...))",
            100 * ins["10-worker"]["overhead"], 30.0, "<=", " %",
            f"LAMMPS-process CPU +{100 * ins['10-worker']['cpu_overhead']:.0f} %")
    mpi = lam.get("mpi", {})
    add("2 MPI ranks vs 1, 10^4 disks, bare LAMMPS run", mpi.get("speedup_bare"), 1.6, ">=",
        "x")
    add(f"2 MPI ranks vs 1, 10^4 disks, with analysis every {mpi.get('every', 10)} steps",
        mpi.get("speedup_insitu"), 1.6, ">=", "x", "analysis in the callback, every rank")
    if "speedup_worker" in mpi:
        add("the same, analysis in the worker process (rank 0)", mpi["speedup_worker"], 1.6,
            ">=", "x", "2 ranks + worker vs 1 rank in the callback mode: "
            f"{mpi['speedup_worker_vs_serial_callback']:.2f}x")
    par = r.get("parallel", {})
    p2 = par.get("processes-2", {})
    paired = p2.get("paired_speedups") or []
    add(f"analyze --workers 2 vs serial, {par.get('frames', 96)} frames of "
        f"{par.get('n', 20000)} disks, whole process (median of {p2.get('runs', 3)}, "
        "interleaved)", p2.get("speedup"), 1.6,
        ">=", "x", (f"efficiency {p2['efficiency']:.2f}; each run against the serial run "
                    f"before it: {', '.join(f'{x:.2f}' for x in paired)}; load {_load(par)}")
        if "efficiency" in p2 else "")
    return out


def _alternating_note(alt: dict, kind: str = "") -> str:
    """Each callback segment (of ``kind``: "" or "overlap_") against the mean of the bare
    segments beside it, the callback per frame and the bare speed."""
    per_step = 1e3 * median(alt["bare_s"]) / alt["steps"]
    frames = alt["segments"] * alt["frames_per_segment"]
    note = ("each segment against the bare ones beside it: "
            + ", ".join(f"{100 * (x - 1):+.0f} %" for x in alt[f"{kind}ratios"])
            + f"; the callback {1e3 * alt[f'{kind}callback_s'] / frames:.1f} ms per frame "
            f"({alt['frames_per_segment']} frames a segment)")
    if not kind and "overlap_ratios" not in alt and "two_ratios" not in alt:
        # (the analysis time is of every segment)
        note += f", analysis {1e3 * alt['analysis_s'] / alt['frames']:.1f} ms of it"
    if not kind and "extract_overhead" in alt:
        note += (f"; its segments with the frames made and not analysed (LAMMPS's computes, "
                 f"the frame, the blow-up check) {100 * alt['extract_overhead']:+.0f} %, "
                 f"{1e3 * alt['extract_callback_s'] / frames:.1f} ms per frame in the callback")
    return note + f"; bare {per_step:.2f} ms per step"


def _insitu_note(ins: dict) -> str:
    """The callback mode's added CPU, its extraction alone and the analysis per frame."""
    k = ins.get("10", {})
    if "cpu_overhead" not in k:
        return ""
    note = f"added CPU {100 * k['cpu_overhead']:.0f} %"
    if "cpu_overhead" in ins.get("10-extract", {}):
        note += (f", of which making the frames (LAMMPS computes, frame, blow-up check) "
                 f"{100 * ins['10-extract']['cpu_overhead']:.0f} %")
    note += f"; analysis {1e3 * k['analysis_per_frame_s']:.1f} ms per frame"
    if k.get("callback_s") and k.get("frames"):
        note += (f", the whole callback (frame, blow-up check, analysis) "
                 f"{1e3 * k['callback_s'] / k['frames']:.1f} ms")
    fx = ins.get("10-fixes", {})
    if "overhead" in fx:
        note += f"; the callback's fixes alone (empty callback) {100 * fx['overhead']:+.0f} %"
    if k.get("all_overhead"):
        note += ("; each round against its bare run: "
                 + ", ".join(f"{100 * x:+.0f} %" for x in k["all_overhead"]))
    loads = (ins.get("0", {}).get("all_load_1min_at_end", [])
             + k.get("all_load_1min_at_end", []))
    if loads:
        note += f"; 1-min load {min(loads):.1f}-{max(loads):.1f}"
    return note


def _steady_note(f: dict) -> str:
    """What the steady target's runs spent in the system, their CPU spread and the load."""
    a = f.get("analyze_process", {})
    parts = []
    if "all_process_sys_s" in a:
        parts.append(f"system time {min(a['all_process_sys_s']):.2f}-"
                     f"{max(a['all_process_sys_s']):.2f} s")
    if "steady_cpu" in f:
        parts.append(f"CPU time slowest / median {f['steady_cpu']:.2f}x")
    if "steady_host" in f:
        parts.append(f"a fixed CPU loop timed before each run (the host's speed): slowest / "
                     f"median {f['steady_host']:.2f}x, before the slowest run "
                     f"{f['host_at_slowest']:.2f}x its median")
    steal = a.get("all_process_steal_s")
    walls = a.get("all_process_wall_s")
    if steal and walls and len(steal) == len(walls):
        slowest = max(range(len(walls)), key=walls.__getitem__)
        parts.append(f"CPU time taken by the hypervisor (steal, both cores) during the "
                     f"slowest run {steal[slowest]:.2f} s, median run {median(steal):.2f} s")
    reported = a.get("all_reported_to_host_mb")
    if reported and walls and len(reported) == len(walls):
        mid = median(walls)
        slow = [k for k, w in enumerate(walls) if w > 1.2 * mid]
        rest = [k for k in range(len(walls)) if k not in slow]
        # a burst reported in a run's window or the next one's (the counter moves when the
        # host has taken the pages, after the guest's allocations may have met them)
        near = [k for k in slow if any(reported[j] > 0 for j in (k, k + 1) if j < len(walls))]
        parts.append(f"freed memory handed back to the host by the VM (free page reporting) "
                     f"over the runs {sum(reported):.0f} MB, in {sum(x > 0 for x in reported)} "
                     f"of the {len(walls)} runs' windows; of the {len(slow)} runs slower than "
                     f"1.2x the median, {len(near)} had a report in their window or the next"
                     f" run's, against {sum(reported[k] > 0 for k in rest)} of the other "
                     f"{len(rest)} in their own")
    if "all_load_1min_at_end" in a:
        parts.append(f"1-min load {min(a['all_load_1min_at_end']):.1f}-"
                     f"{max(a['all_load_1min_at_end']):.1f}")
    return "; ".join(parts)


def _load(par: dict) -> str:
    loads = [x for k, v in par.items() if isinstance(v, dict) for x in v.get("load_1min", [])]
    return f"1-min load {min(loads):.1f}-{max(loads):.1f} on 2 cores" if loads else "unknown"


def _parallel_section(par: dict) -> list[str]:
    L = ["## Trajectories in parallel\n"]
    L.append(f"`dem-strain analyze` of one uncompressed dump pair of {par['frames']} frames of "
             f"{par['n']} disks ({par['files_mb']:.0f} MB), whole process (start, imports, "
             "index, analysis, JSON), median of the runs, which are interleaved (serial, "
             "then each backend, repeated: the machine's speed drifts between minutes); CPU "
             "is the process tree's (workers "
             "included). Speed-up and efficiency against the serial run; overhead = extra "
             "core-seconds per frame, (workers x wall - serial wall) / frames, and the same "
             "in CPU. Every output was compared with the serial JSON (frames, increments, "
             f"total): `bit for bit`. The machine is shared: {_load(par)}.\n")
    L.append("| run | workers | wall (s) | CPU (s) | speed-up | efficiency | overhead / frame "
             "(ms, wall) | (ms, CPU) | pool start (s) | peak RSS (MB) | bit for bit |")
    L.append("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |")
    names = {"serial": "`analyze` (serial)",
             "processes-1": "`--backend multiprocessing --workers 1`",
             "processes-2": "`--workers 2`", "dask-2": "`--backend dask --workers 2` "
             "(LocalCluster made by the call)", "mpi-1": "`mpiexec -n 1 ... --backend mpi`",
             "mpi-2": "`mpiexec -n 2 ... --backend mpi`"}
    for key, name in names.items():
        x = par.get(key)
        if not x:
            continue
        if "error" in x:
            L.append(f"| {name} | {x.get('workers', '')} | failed: {x['error'][-200:]} |")
            continue
        same = {True: "yes", False: "**no**", None: "(reference)"}[x.get("same_as_serial")]
        L.append(f"| {name} | {x['workers']} | {x['process_wall_s']:.2f} | "
                 f"{x['process_cpu_s']:.2f} | {x['speedup']:.2f}x | {x['efficiency']:.2f} | "
                 f"{1e3 * x['overhead_per_frame_s']:.1f} | "
                 f"{1e3 * x['cpu_overhead_per_frame_s']:.1f} | "
                 f"{_fmt(x.get('start_s'), 2) if x.get('start_s') is not None else ''} | "
                 f"{x['process_peak_mb']:.0f} | {same} |")
    L.append("")
    d = par.get("dask-2", {})
    if d.get("speedup_after_start"):
        L.append(f"The Dask run spends {d['start_s']:.1f} s starting its LocalCluster (worker "
                 "processes spawned, not forked); without that start-up, as with a running "
                 f"scheduler (`--scheduler ADDRESS`), it is {d['speedup_after_start']:.2f}x.\n")
    c = par.get("costs", {})
    est = par.get("estimate")
    if c and "error" not in c and est:
        L.append("### Per-frame costs and an estimate for more workers\n")
        L.append("Measured in one process on the first frames of the same files "
                 "(`python -m dem_strain.bench.tasks parallel-costs --atoms A --contacts C`):\n")
        L.append("| cost per frame | ms |")
        L.append("| --- | ---: |")
        for key, text in (("serial_per_frame_s", "serial analysis (read + compute)"),
                          ("read_per_frame_s", "read: parse + validate both dumps"),
                          ("network_per_frame_s", "network alone (paid again per chunk)"),
                          ("index_per_frame_s", "index (parent, serial)"),
                          ("handback_per_frame_s", "hand-back: pickle a chunk's results"),
                          ("split_per_frame_s", "stream read by the parent (gzip/pipe input)"),
                          ("gunzip_per_frame_s", "gunzip of a frame (parent, stream input)"),
                          ("stream_handout_per_frame_s", "hand-out of a frame's bytes")):
            L.append(f"| {text} | {1e3 * c[key]:.2f} |")
        L.append(f"\nA frame is {c['bytes_per_frame'] / 1e6:.1f} MB of dump text; a chunk's "
                 f"results come back as {c['result_bytes_per_frame'] / 1e3:.1f} kB per frame.\n")
        L.append("Estimate (the model in `dem_strain.bench.runner.parallel_estimate`): the "
                 "parent's part stays serial (process start, imports and JSON: "
                 f"{est['fixed_s']:.2f} s; pool start {est['pool_start_s']:.2f} s; index and "
                 f"hand-back {1e3 * est['parent_per_frame_s']:.2f} ms per frame), chunks run "
                 "in rounds of p workers, each chunk paying one extra read and network for "
                 "the frame it shares with the previous chunk; perfect machines otherwise "
                 "(a core per worker, files served at any rate).\n")
        L.append("| frames | workers | chunk | speed-up | efficiency |")
        L.append("| ---: | ---: | ---: | ---: | ---: |")
        for row in est["rows"]:
            L.append(f"| {row['frames']} | {row['workers']} | {row['chunk']} | "
                     f"{row['speedup']:.1f}x | {row['efficiency']:.2f} |")
        fs = est["file_system_bound_workers"]
        L.append("")
        L.append("Where reading becomes the bound: each worker consumes "
                 f"{c['bytes_per_frame'] / 1e6:.1f} MB per {1e3 * est['serial_per_frame_s']:.0f} "
                 f"ms, so a file system serving 1 GB/s feeds about {fs['1.0']:.0f} workers "
                 f"and 3 GB/s about {fs['3.0']:.0f}; past that the speed-up is the file "
                 "system's. A gzipped or piped dump is read by the parent alone "
                 f"({1e3 * est['stream_parent_per_frame_s']:.1f} ms per frame): it feeds about "
                 f"{est['stream_bound_workers']:.0f} workers. MDAnalysis reports about 3.4x at "
                 "4 workers and 6x at 16 for its parallel `run(backend=...)`; the model above "
                 "says where we stand against that on a machine with that many cores.\n")
    return L


def _fmt(x, nd=3):
    return "n/a" if x is None else f"{x:.{nd}g}"


def markdown(r: dict, figs: list[str], json_name: str) -> str:
    m = r["machine"]
    v = m["versions"]
    L = []
    L.append("# Benchmarks\n")
    L.append("Written by `make bench` (`dem-strain bench --json docs/bench/benchmarks.json`); "
             "every number below comes from that one run"
             + (" (**quick mode: small sizes, not the targets' sizes**)" if r.get("quick") else "")
             + f". Raw numbers: [`{json_name}`](bench/{json_name}).\n")
    L.append("## Machine\n")
    L.append(f"- CPU: {m['cpu']}, {m['cores']} cores; RAM {_fmt(m['ram_gb'])} GB; "
             f"{m['platform']}")
    L.append(f"- Python {v['python']}, numpy {v['numpy']}, scipy {v['scipy']}, pandas "
             f"{v['pandas']}, lammps {v['lammps']}, mpi4py {v['mpi4py']}, OVITO {v['ovito']}, "
             f"networkx {v['networkx']}, shapely {v['shapely']}")
    la, lb = m.get("load_at_start"), m.get("load_at_end")
    probes = [f["steady_host"] for f in r.get("files", {}).get("scenes", {}).values()
              if isinstance(f, dict) and "steady_host" in f]
    drift = (f"; in this run a fixed CPU loop, timed before each of the steady target's "
             f"`analyze` runs, took up to {max(probes):.2f}x its median time" if probes else "")
    L.append(f"- Run {m['date_utc']}, {r.get('bench_wall_s', 0) / 60:.1f} min; load average "
             f"{_fmt(la[0] if la else None, 2)} at the start, {_fmt(lb[0] if lb else None, 2)} "
             f"at the end on {m['cores']} cores (the bench's own two-process sections "
             "included). The machine is a virtual machine whose speed moves between minutes "
             f"with no load or steal to show for it{drift}. So each figure is the **median "
             f"of {r['params']['repeat']} runs** unless it says otherwise, comparisons are "
             "interleaved, and process CPU time is given beside wall time.")
    L.append("- Each measurement runs in a fresh child process; peak memory is that "
             "process's peak RSS (`os.wait4`, the number `/usr/bin/time -v` prints as "
             "\"Maximum resident set size\"). Children run with `OMP_NUM_THREADS=1 "
             "OPENBLAS_NUM_THREADS=1`: one core, except that the compiled kernel's dump "
             "parser splits a body above 8 MB between two threads (the dump-file sections; "
             "OVITO runs on its default threads there).\n")
    L.append("## Targets\n")
    L.append("| target | measured | met |")
    L.append("| --- | --- | --- |")
    for t in _targets(r):
        met = "n/a" if t["met"] is None else ("yes" if t["met"] else "**no**")
        L.append(f"| {t['target']} | {t['text']} | {met} |")
    L.append("")
    L.append("Why the missed ones are missed and what would close them: see "
             "[Notes](#notes-on-the-targets).\n")

    sc = r.get("scale", {})
    if sc.get("lattice"):
        L.append("## Time and memory versus N (one snapshot from memory)\n")
        L.append("One snapshot = what a trajectory does per frame: `validated()`, the contact "
                 "network (pruning, rotation system, face labelling, areas, centroids, "
                 "polygon vectors), stress (8) and (4), identity (25), and the increment (19) "
                 "from the previous frame's network. Scenes: `lattice` is a periodic "
                 "triangular lattice of polydisperse disks, jittered, with 30 % of the "
                 "contacts removed at random (mean coordination ~4.2 before pruning, with "
                 "rattlers and dangling chains), made by `dem_strain.bench.scenes`; "
                 "`delaunay` is the periodic Delaunay network of random points "
                 "(`dem_strain.scenes.random_periodic_network`, slow to make, so smaller N). "
                 "Rows are in spatial order, ids shuffled (as in a dump of a spatially "
                 "sorted LAMMPS run).\n")
        L.append("| scene | N | contacts | CPU (s) | wall (s) | validate | network | "
                 "stress, identity, fabric | increment | peak RSS (MB) | identity residual | "
                 "(19) vs cell |")
        L.append("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: "
                 "| ---: |")
        for kind in ("lattice", "delaunay"):
            for x in sc.get(kind, []):
                p = x.get("parts_cpu_s", x["parts_s"])
                L.append(f"| {kind} | {x['n_particles']} | {x['n_contacts']} | "
                         f"{x['cpu_s']:.3g} | {x['wall_s']:.3g} | {p['validate']:.3g} | "
                         f"{p['network']:.3g} | {p['stress+identity']:.3g} | "
                         f"{p['increment']:.3g} | {x['process_peak_mb']:.0f} | "
                         f"{x['identity_residual']:.1e} | {x['increment_vs_cell']:.1e} |")
        L.append("")
        for kind in ("lattice", "delaunay"):
            fit = sc.get(f"{kind}_fit")
            if fit:
                L.append(f"- Growth law ({kind}, CPU time, N >= {fit['from_n']}): t = "
                         f"{fit['prefactor']:.3g} N^{fit['exponent']:.2f} s.")
        L.append("- Both frames are loaded from the scene cache (`python -m "
                 "dem_strain.bench.tasks make-scene`), the new one as a reader hands it over "
                 "(nothing validated or cached), so the process peak is what a trajectory "
                 "holds: the interpreter and imports (~90 MB), both snapshots, the previous "
                 "frame's network, and the frame's own work. Each size analyses that frame "
                 "three times, loaded afresh each time as a trajectory's frames are: the "
                 "times are the median of the second and third (a trajectory's per-frame "
                 "cost: memory the frame before freed is reused), and the first frame of "
                 "the process, which pays for the system zeroing fresh pages, is reported "
                 "apart in the targets.")
        L.append("- Columns after wall: CPU seconds of each part. \"stress, identity, "
                 "fabric\" is `analyze_frame` (stress (8), (4), identity (25), fabric and "
                 "anisotropy); at small N it is mostly the one-off import of the fabric "
                 "module (~3 ms).\n")
        if "scale.png" in figs:
            L.append("![time and memory vs N](bench/scale.png)\n")

    fs = r.get("files", {}).get("scenes", {})
    if fs:
        n = r["files"]["n"]
        L.append(f"## {n} disks from LAMMPS dump files: whole processes\n")
        L.append("One frame per file, written by `dem_strain.writers` (`dump custom` id type x "
                 "y radius ix iy; `dump local` id1 id2 fx fy dx dy; 17 significant digits). "
                 "Each command is a fresh process, timed from start to exit: the interpreter, "
                 "the imports and the work. `analyze` is run "
                 f"{r['files']['steady_runs']} times after one run not counted (median, and "
                 "the slowest against it); "
                 "the pandas baseline is the **fastest** of its runs.\n")
        L.append("| scene | command | wall (s) | CPU (s) | system (s) | peak RSS (MB) |")
        L.append("| --- | --- | ---: | ---: | ---: | ---: |")
        for kind, f in fs.items():
            a, p = f["analyze_process"], f["pandas_process"]
            L.append(f"| {kind}: {f['n_particles']} disks, {f['n_contacts']} contacts, "
                     f"{f['files']['atoms_mb']:.1f} + {f['files']['contacts_mb']:.1f} MB | "
                     "`dem-strain analyze --atoms A --contacts C --json o.json` | "
                     f"{a['process_wall_s']:.3g} (runs {min(a['all_process_wall_s']):.3g}-"
                     f"{max(a['all_process_wall_s']):.3g}) | {a['process_cpu_s']:.3g} | "
                     f"{a.get('process_sys_s', float('nan')):.2g} | "
                     f"{a['process_peak_mb']:.0f} |")
            L.append(f"| | `python -c \"import pandas as pd; [pd.read_csv(f, sep=' ', "
                     f"skiprows=9, header=None) for f in (A, C)]\"` | "
                     f"{f['pandas_fastest_s']:.3g} (fastest; median "
                     f"{p['process_wall_s']:.3g}) | {f['pandas_fastest_cpu_s']:.3g} | "
                     f"{p.get('process_sys_s', float('nan')):.2g} | "
                     f"{p['process_peak_mb']:.0f} |")
            ov = f.get("ovito_process")
            if ov:
                L.append(f"| | OVITO: `import_file(A)`, 2D cell, `AtomicStrainModifier(cutoff="
                         f"1.5)`, `compute()` | {ov['process_wall_s']:.3g} | "
                         f"{ov['process_cpu_s']:.3g} | {ov.get('process_sys_s', float('nan')):.2g}"
                         f" | {ov['process_peak_mb']:.0f} |")
            api = f.get("api_process")
            if api:
                L.append(f"| | `python -c \"from dem_strain import analyze; ...\"` + JSON "
                         f"(imports {api['import_s']:.3g} s, work {api['wall_s']:.3g} s) | "
                         f"{api['process_wall_s']:.3g} | {api['process_cpu_s']:.3g} | "
                         f"{api.get('process_sys_s', float('nan')):.2g} | "
                         f"{api['process_peak_mb']:.0f} |")
            L.append(f"| | pandas: import {p['import_s']:.3g} s, parse {p['wall_s']:.3g} s "
                     "(inside its process, medians) | | | | |")
        L.append("")
        for kind, f in fs.items():
            L.append(f"- {kind}: analyze / pandas **{f['ratio_pandas']:.2f}x** (CPU "
                     f"{f['ratio_pandas_cpu']:.2f}x)"
                     + (f", analyze / OVITO **{f['ratio_ovito']:.2f}x**" if "ratio_ovito" in f
                        else "") + f", slowest / median run {f['steady']:.2f}x.")
        L.append("\nReproduce: `/usr/bin/time -v dem-strain analyze --atoms A --contacts C "
                 "--json o.json` against `/usr/bin/time -v python -c \"import sys, pandas as "
                 "pd; [pd.read_csv(f, sep=' ', skiprows=9, header=None) for f in "
                 "sys.argv[1:]]\" A C`.\n")
    f = fs.get("lattice", {})
    o = r.get("ovito", {})
    if o:
        L.append("## Against OVITO\n")
        if not o.get("available"):
            L.append(f"OVITO could not be run here: {o.get('why')}\n")
        else:
            L.append(f"OVITO {o['version']} (`pip install ovito`, headless): "
                     "`import_file(atoms.dump)` (its LAMMPS dump reader), a 2D cell, and "
                     f"`AtomicStrainModifier(cutoff={o['cutoff']})` with reference frame 0 and "
                     "deformation gradients output; `pipeline.compute(k)` timed per frame. "
                     "Ours: `dem_strain.analyze` on the dump custom + dump local pair of the "
                     "same frames (read, validate, network, stress, identity, increment). "
                     f"Scene: the {f.get('n_particles', '')}-disk lattice, 3 frames (reference "
                     "+ two sheared and compressed frames with non-affine noise). Per frame = "
                     "the last frame (reader warm, OVITO's reference frame cached).\n")
            L.append("| | per frame (s) | all frames (s) |")
            L.append("| --- | ---: | ---: |")
            L.append(f"| ours | {o['ours_frame_s']:.3g} | "
                     f"{', '.join(f'{x:.3g}' for x in o['ours']['frame_s'])} |")
            L.append(f"| OVITO, default threads ({o['ovito']['threads']}) | "
                     f"{o['ovito_frame_s']:.3g} | "
                     f"{', '.join(f'{x:.3g}' for x in o['ovito']['frame_s'])} |")
            L.append(f"| OVITO, 1 thread | {o['ovito_1thread_frame_s']:.3g} | "
                     f"{', '.join(f'{x:.3g}' for x in o['ovito_1thread']['frame_s'])} |")
            L.append("")
            L.append(f"Ratio ours / OVITO: **{o['ratio']:.2f}x** (OVITO on its default threads), "
                     f"{o['ratio_1thread']:.2f}x (OVITO on one thread). Note OVITO's reader "
                     "reads only the particles file; we also read and check the contact file.\n")
        if "files.png" in figs:
            L.append("![files](bench/files.png)\n")
    acc = r.get("lammps", {}).get("accuracy")
    if acc:
        L.append("### Error in the cell-average deformation gradient over a deforming LAMMPS "
                 "run\n")
        L.append(f"A LAMMPS simple-shear run (`shear.in` on the packing below, "
                 f"{r['lammps']['n']} disks, "
                 f"{acc['steps']} steps, dumps every {acc['dump_every']} steps: "
                 f"{acc['frames']} frames, written by the runner). Cell F = H(t) H(0)^-1.\n")
        L.append("| method | F_xx | F_xy | F_yx | F_yy | max abs error vs cell |")
        L.append("| --- | ---: | ---: | ---: | ---: | ---: |")
        for name, F, err in (("cell", acc["F_cell"], 0.0),
                             ("ours: prod (I + theta_k), eq. (19)", acc["ours_F"],
                              acc["ours_error"]),
                             ("OVITO: mean of atomic F (cutoff 1.5, frame 0 ref)",
                              acc.get("ovito_F"), acc.get("ovito_error"))):
            if F is None:
                L.append(f"| {name} | | | | | {acc.get('ovito_why', 'n/a')} |")
                continue
            L.append(f"| {name} | {F[0][0]:.12f} | {F[0][1]:.12f} | {F[1][0]:.3e} | "
                     f"{F[1][1]:.12f} | {err:.2e} |")
        L.append("")
    ref = r.get("reference")
    if ref and isinstance(ref, list):
        L.append("## Fast path vs the networkx / shapely reference\n")
        L.append("| N | contacts | fast (s) | reference (s) | speed-up | runs | max abs "
                 "difference of polygon vectors |")
        L.append("| ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
        for x in ref:
            L.append(f"| {x['n_particles']} | {x['n_contacts']} | {x['fast_s']:.3g} | "
                     f"{x['reference_s']:.3g} | {x['speedup']:.0f}x | {x['runs']} | "
                     f"{x['max_polygon_vector_difference']:.1e} |")
        slow = max(x["reference_s"] for x in ref)
        L.append(f"\nThe reference at 10^5 takes {slow:.0f} s: it is run once (`runs`). Both "
                 "include the same pruning and layout (`build_graph`); the network is the "
                 "`lattice` scene.\n")
    st = r.get("streaming")
    if st and isinstance(st, list):
        L.append("## Memory of a many-frame analysis\n")
        L.append("`dem-strain analyze` of dump pairs with more and more frames of the same "
                 f"{r['params']['stream_n']}-disk scene: the readers hold one frame, the "
                 "trajectory the previous frame's network, so the peak stays flat while the "
                 "files grow.\n")
        L.append("| frames | dump files (MB) | peak RSS (MB) | wall (s) |")
        L.append("| ---: | ---: | ---: | ---: |")
        for x in st:
            L.append(f"| {x['frames']} | {x['file_mb']:.1f} | {x['peak_mb']:.0f} | "
                     f"{x['wall_s']:.3g} |")
        L.append("")
        if "streaming.png" in figs:
            L.append("![streaming](bench/streaming.png)\n")
    lam = r.get("lammps", {})
    if lam.get("insitu"):
        L.append("## In-situ cost in a LAMMPS run\n")
        L.append(f"About {lam['n']} disks: a jammed periodic packing, a triangular lattice "
                 "with 3 % vacancies and diameters 1 + U(5e-4, 2e-3) so that neighbours overlap "
                 "(`dem_strain.bench.insitu.lattice_restart`: `read_data` + `write_restart`, "
                 "cached, made in seconds where `prepare.in` takes minutes, see the notes), then "
                 f"`shear.in` and one `run {lam['steps']}` with "
                 "`LammpsRun.run(steps, analyze_every=k, callback=...)`; the callback does "
                 "the full per-frame analysis (network, stress, identity, increment from the "
                 "previous frame). Bare = the same run without extraction. The runs are "
                 "interleaved, round after round (every mode once per round; the bare run "
                 "and k = 10 in the callback two rounds more), so a drift of the machine "
                 "falls on all modes alike: wall and CPU are medians over the rounds, and "
                 "the added time is the median over the rounds of the run's time over the "
                 "bare run's of the same round.\n")
        L.append("| k | wall (s) | CPU (s) | frames | added wall time | added CPU | "
                 "analysis per frame (s) |")
        L.append("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
        names = {"-worker-extract": " (worker process, frames made, no analysis)",
                 "-worker": " (worker process)", "-extract": " (extraction only, no analysis)",
                 "-fixes": " (the callback's fixes, empty callback: no frame)"}
        for k, x in lam["insitu"].items():
            add = "" if k == "0" else f"{100 * x['overhead']:.0f} %"
            cpu = "" if k == "0" else f"{100 * x['cpu_overhead']:.0f} %"
            per = "" if k == "0" or not x["frames"] else f"{x['analysis_per_frame_s']:.3g}"
            name = "bare" if k == "0" else k
            for suffix, text in names.items():
                if name.endswith(suffix):
                    name = name[:-len(suffix)] + text
                    break
            L.append(f"| {name} | {x['wall_s']:.3g} | {x['cpu_s']:.3g} | "
                     f"{x['frames']} | {add} | {cpu} | {per} |")
        L.append("")
        L.append("CPU is that of the LAMMPS process. \"worker process\": "
                 "`LammpsRun.run(..., worker=AnalysisWorker(analysis))`; the fix-external "
                 "callback only copies the raw LAMMPS arrays into shared memory, and a spawned "
                 "process on the other core makes the frame, checks for a blow-up and runs the "
                 "analysis (`python -m dem_strain.bench.insitu ... --worker`). The worker is "
                 "started before the clock (once per worker, ~0.5 s); the wall time runs until "
                 "it has finished the last frame.\n")
        mpi = lam.get("mpi", {})
        L.append("### MPI\n")
        if "1-0" in mpi:
            e = mpi["every"]
            worker = f"1-{e}-worker" in mpi
            L.append(f"`mpiexec -n R python -m dem_strain.bench.insitu --restart R.restart "
                     f"--steps {lam['steps']} --every k [--worker]` (mpiexec from the `mpich` "
                     "wheel, mpi4py in the venv). In the callback mode every rank gets the "
                     "whole frame (allgather) and runs the analysis; in the worker mode the "
                     "raw arrays are gathered to rank 0 only and its worker analyses them.\n")
            head = f"| ranks | bare (s) | analysis every {e}, callback (s) |"
            L.append(head + (" worker (s) |" if worker else ""))
            L.append("| ---: | ---: | ---: |" + (" ---: |" if worker else ""))
            for ranks in (1, 2):
                row = (f"| {ranks} | {mpi[f'{ranks}-0']['wall_s']:.3g} | "
                       f"{mpi[f'{ranks}-{e}']['wall_s']:.3g} |")
                if worker:
                    row += f" {mpi[f'{ranks}-{e}-worker']['wall_s']:.3g} |"
                L.append(row)
            L.append("")
            text = (f"Speed-up with 2 ranks: **{mpi['speedup_bare']:.2f}x** bare, "
                    f"**{mpi['speedup_insitu']:.2f}x** with analysis every {e} steps in the "
                    "callback")
            if worker:
                text += (f", **{mpi['speedup_worker']:.2f}x** in the worker mode (2 ranks in "
                         f"the worker mode vs 1 in the callback mode: "
                         f"{mpi['speedup_worker_vs_serial_callback']:.2f}x)")
            L.append(text + ".\n")
            L.append(f"Same state on 1 and 2 ranks (the first frame, before any step): stress "
                     f"(8) differs by {mpi['same_state_stress_diff']:.1e} (scale "
                     f"{mpi['same_state_stress_scale']:.3g}); the first increment (19) by "
                     f"{mpi['first_increment_diff']:.1e} (scale "
                     f"{mpi['first_increment_scale']:.2e}); the composed F after the run by "
                     f"{mpi['F_diff']:.1e} (the trajectories themselves drift apart at round-off, "
                     "LAMMPS sums forces in a different order on 2 ranks).")
            if worker:
                L.append(f"The worker mode on 2 ranks against the callback mode on 1: first "
                         f"stress {mpi['worker_same_state_stress_diff']:.1e}, F after the run "
                         f"{mpi['worker_F_diff']:.1e}.")
            L.append("")
        else:
            L.append(f"Not run: {mpi}\n")
        if "lammps.png" in figs:
            L.append("![lammps](bench/lammps.png)\n")
    par = r.get("parallel")
    if par and "serial" in par:
        L.extend(_parallel_section(par))
    L.append("## Notes on the targets\n")
    L.append(r.get("notes", "(none)") + "\n")
    L.append("## How to measure\n")
    L.append("```\nmake bench                                   # everything, ~15 min on 2 cores\n"
             ".venv/bin/dem-strain bench --quick --json /tmp/b.json --doc /tmp/b.md  # small\n"
             ".venv/bin/python -m dem_strain.bench.tasks snapshot --n 1000000     # one size\n"
             ".venv/bin/python -m dem_strain.bench.tasks reference --n 10000\n"
             "/usr/bin/time -v .venv/bin/dem-strain analyze --atoms A --contacts C --json o.json\n"
             "py-spy record -o prof.svg -- .venv/bin/python -m dem_strain.bench.tasks "
             "snapshot --n 1000000\n```\n")
    L.append("Scenes and dump files are cached under `$DEM_STRAIN_BENCH_CACHE` (default "
             "`$TMPDIR/dem_strain_bench`). Extras: `pip install -e \".[bench]\"`.\n")
    return "\n".join(L)


def write(results: dict, json_path: Path, doc_path: Path) -> None:
    from ..plots.bench import plot_benchmarks
    figs = plot_benchmarks(results, json_path.parent)
    notes = json_path.parent / "notes.md"  # hand-written: why targets are missed, profiles
    if notes.exists():
        results = dict(results, notes=notes.read_text().strip())
    rel = os.path.relpath(json_path, doc_path.parent / "bench") if json_path.parent.name == \
        "bench" else json_path.name
    text = markdown(results, figs, os.path.basename(rel))
    doc_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = doc_path.with_suffix(".tmp")
    tmp.write_text(text)
    os.replace(tmp, doc_path)


__all__ = ["markdown", "write"]
