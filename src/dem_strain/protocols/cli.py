"""CLI commands of the protocol layer: ``run``, ``verify`` and ``study speed-accuracy``."""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from .. import options as O
from ..errors import InputError

PROTOCOL_NAMES = ("biaxial", "shear", "biaxial-walls")


_particles = O.integer(*O.PARTICLES)
_seed = O.integer(*O.SEED)
_every = O.integer(*O.EVERY)
_strain = O.number(*O.STRAIN, lo_open=True)
_mu = O.number(*O.FRICTION)


def register(sub, studies) -> None:
    """Add ``run``, ``verify`` and ``study speed-accuracy``."""
    p = sub.add_parser("run", help="run a shipped LAMMPS protocol with in-situ analysis",
                       description="Run prepare / biaxial / shear / biaxial-walls from the "
                       "shipped decks (preparing an assembly first when none is given); "
                       "writes results.json (the analyze contract plus a verification "
                       "block), frames.csv, increments.csv and verification.csv into --out.")
    p.add_argument("protocol", choices=("prepare",) + PROTOCOL_NAMES)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--particles", type=_particles, default=1001,
                   help=f"number of disks to prepare {O.span(*O.PARTICLES)}")
    p.add_argument("--strain", type=_strain, default=0.01,
                   help="engineering strain of the loaded direction "
                   f"{O.span(*O.STRAIN, lo_open=True)}; at least 2 time steps")
    p.add_argument("--analyze-every", type=_every, default=100, metavar="K",
                   help=f"analyse every K steps {O.span(*O.EVERY)}")
    p.add_argument("--dump-every", type=_every, default=None, metavar="K",
                   help="also write atoms.dump and contacts.dump every K steps "
                   f"{O.span(*O.EVERY)}; default: no dumps)")
    p.add_argument("--seed", type=_seed, default=4711, help=f"seed {O.span(*O.SEED)}")
    p.add_argument("--restart", default=None, help="start from this prepared restart file "
                   "(default: prepare one in --out)")
    p.add_argument("--mu", type=_mu, default=0.5,
                   help=f"friction coefficient {O.span(*O.FRICTION)} (0: frictionless, "
                   "rotation not integrated)")
    p.add_argument("--worker", action="store_true",
                   help="analyse in a separate process on a spare core while LAMMPS steps on "
                   "(same numbers; an analysis error stops LAMMPS a frame or two late)")
    p.add_argument("--stop-on-failure", action="store_true",
                   help="stop at the first frame where the method fails (the network no "
                   "longer percolates); by default such a frame is recorded as failed in "
                   "results.json and the run goes on")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the results of a previous run in --out (refused otherwise)")
    p.set_defaults(func=_cmd_run)

    v = sub.add_parser("verify", help="micro vs macro on the paper's 1001 disks",
                       description="Run the protocols, compare micro (19) with the box (29)/"
                       "(30) per increment and in total, and stress (8) with LAMMPS's virial; "
                       "exit non-zero when a tolerance (1e-10) fails.")
    v.add_argument("--protocol", choices=PROTOCOL_NAMES + ("all",), default="all",
                   help="which protocol to verify")
    v.add_argument("--particles", type=_particles, default=1001,
                   help=f"number of disks {O.span(*O.PARTICLES)}")
    v.add_argument("--strain", type=_strain, default=0.02,
                   help=f"strain of each protocol {O.span(*O.STRAIN, lo_open=True)}")
    v.add_argument("--analyze-every", type=_every, default=100, metavar="K",
                   help=f"analyse every K steps {O.span(*O.EVERY)}")
    v.add_argument("--seed", type=_seed, default=4711, help=f"seed {O.span(*O.SEED)}")
    v.add_argument("--work", default="out/verify", help="folder for the prepared assembly "
                   "and the figure")
    v.add_argument("--json", default=None, help="write the verification record here "
                   "(default: none)")
    v.set_defaults(func=_cmd_verify)

    s = studies.add_parser("speed-accuracy", help="error vs analysis interval and strain rate, "
                           "against wall time", description="(a) accumulated strain error vs "
                           "analysis interval, exact vs additive composition; (b) stress-form "
                           "mismatch and inertial number vs strain rate; with wall times.")
    s.add_argument("--out", default=None, help="output folder (default: a new folder "
                   "./speed-accuracy-<UTC date-time>, printed; never the committed docs/)")
    s.add_argument("--particles", type=_particles, default=400,
                   help=f"number of disks {O.span(*O.PARTICLES)}")
    s.add_argument("--seed", type=_seed, default=4711, help=f"seed {O.span(*O.SEED)}")
    s.add_argument("--quick", action="store_true", help="a small version (for tests)")
    s.set_defaults(func=_cmd_speed_accuracy)


# What a run writes into --out (besides the dumps): results.json is the analyze contract
# (frames, increments, total) plus one verification block; frames.csv and increments.csv
# have the columns of `dem-strain analyze --csv`; verification.csv what was compared.
RUN_FILES = ("results.json", "frames.csv", "increments.csv", "verification.csv")
RUN_OUTPUTS = RUN_FILES + ("atoms.dump", "contacts.dump", "analyze.sh")


def write_run(out: Path, result, complete: bool = True, *, error=None,
               interrupted: str | None = None) -> None:
    """The files of :data:`RUN_FILES` for the frames analysed so far, together or not at
    all: ``results.json`` (the analyze contract ``frames``, ``increments``, ``total``, one
    ``verification`` block, and ``complete``), ``frames.csv`` and ``increments.csv`` (the
    columns of ``dem-strain analyze --csv``) and ``verification.csv`` (per frame, what was
    compared with LAMMPS); on a failed run with the error and the step it happened at, on
    an interrupted one with the signal."""
    from ..interrupts import deferred
    from ..reports import OutputSet, strict_json
    with deferred():  # a further signal waits until every file is in place
        _write_record(out, result, complete, error, interrupted, OutputSet, strict_json)


def _write_record(out, result, complete, error, interrupted, OutputSet, strict_json) -> None:
    from ..reports import csv_text
    record = result.as_dict()
    record["complete"] = complete
    if error is not None:
        record["error"] = str(error)
        step = getattr(error, "timestep", None)
        if step is None and result.frames:
            step = result.frames[-1].timestep  # the last frame analysed before it
        record["error_step"] = step
    if interrupted is not None:
        record["interrupted"] = interrupted
    with OutputSet() as outputs:  # all or none
        outputs.open(out / "results.json").write(strict_json(record))
        for name, table in (("frames.csv", result.trajectory.frames_table()),
                            ("increments.csv", result.trajectory.increments_table()),
                            ("verification.csv", result.verification_table())):
            outputs.open(out / name).write(csv_text(table))


def _clear_previous_run(out: Path, overwrite: bool) -> None:
    """A previous run's results in ``out`` are refused (or removed with --overwrite), so
    that a new run never leaves an old complete results.json beside its own dumps."""
    old = [out / name for name in RUN_OUTPUTS if (out / name).exists()]
    if not old:
        return
    if not overwrite:
        names = ", ".join(p.name for p in old)
        raise InputError(f"--out holds a previous run's results ({names}); choose another "
                         "folder or give --overwrite", file=str(out))
    for path in old:
        path.unlink()


def _cmd_run(args) -> int:
    from ..errors import DemStrainError
    from .verify import PROTOCOLS, check_run_length, prepare_assembly, run_protocol
    if args.protocol != "prepare" and not PROTOCOLS[args.protocol].walls:
        check_run_length(args.protocol, args.strain)  # refused before anything is prepared
    out = Path(args.out)
    restart = Path(args.restart) if args.restart else None
    if restart is not None and not restart.is_file():
        raise InputError(f"no restart file at {restart}")
    made = [p for p in [out, *out.parents] if not p.exists()]  # removed again on failure
    try:
        out.mkdir(parents=True, exist_ok=True)
        if args.protocol != "prepare":
            _clear_previous_run(out, args.overwrite)
        if args.protocol == "prepare" or restart is None:
            restart = prepare_assembly(out, args.particles, args.seed, mu=args.mu)
            if not args.quiet:
                print(f"prepared {args.particles} disks: {restart}")
            if args.protocol == "prepare":
                return 0
        started = []
        try:
            result = run_protocol(args.protocol, restart, strain=args.strain,
                                  analyze_every=args.analyze_every, dump_every=args.dump_every,
                                  dump_dir=out, mu=args.mu, on_start=started.append,
                                  worker=args.worker, stop_on_failure=args.stop_on_failure)
        except KeyboardInterrupt as exc:
            # keep every finished frame, marked as such
            if started:
                write_run(out, started[0], complete=False,
                           interrupted=getattr(exc, "signal_name", "SIGINT"))
                print(f"dem-strain: interrupted; {len(started[0].frames)} finished frame(s) "
                      f"kept in {out}", file=sys.stderr)
            raise
        except DemStrainError as exc:
            # every frame analysed before the error is kept, with the error and its step
            if started:
                write_run(out, started[0], complete=False, error=exc)
                print(f"dem-strain: {len(started[0].frames)} analysed frame(s) kept in "
                      f"{out / 'results.json'}", file=sys.stderr)
            raise
    except BaseException:
        for folder in made:  # innermost first
            _remove_if_empty(folder)
        raise
    write_run(out, result)
    if not args.quiet:
        print_table([result])
        if result.strain_note() is not None:
            what = "F_xy" if args.protocol == "shear" else "|H/H0 - 1|"
            print(f"strain reached {what} = {result.strain_reached:.6g} for --strain "
                  f"{args.strain:g}: {result.strain_note()}")
        print(f"wrote {', '.join(str(out / name) for name in RUN_FILES)}")
        if args.dump_every is not None:
            from .runner import analyze_command
            print(f"read the dumps back with (also in {out / 'analyze.sh'}):\n  "
                  + analyze_command(out, result.wall_fixes))
    return 0


def _remove_if_empty(folder: Path) -> None:
    try:
        folder.rmdir()
    except OSError:
        pass


def _cmd_verify(args) -> int:
    from ..reports import atomic_write_json
    from .verify import PROTOCOLS, check_run_length, prepare_assembly, run_protocol
    names = PROTOCOLS if args.protocol == "all" else (args.protocol,)
    for name in names:
        if not PROTOCOLS[name].walls:
            check_run_length(name, args.strain)  # refused before anything is prepared
    t0 = time.perf_counter()
    work = Path(args.work)
    restart = prepare_assembly(work, args.particles, args.seed)
    names = PROTOCOL_NAMES if args.protocol == "all" else (args.protocol,)
    results = []
    for name in names:
        results.append(run_protocol(name, restart, strain=args.strain,
                                    analyze_every=args.analyze_every))
    record = {"lammps_version": results[0].lammps_version,
              "protocols": [r.as_dict() for r in results],
              "wall_time_s": time.perf_counter() - t0}
    try:
        from ..plots.verification import plot_strain_paths
        figure = plot_strain_paths(results, work / "strain-paths.png")
        record["figure"] = str(figure)
    except ImportError:  # pragma: no cover - matplotlib is a dependency
        pass
    if args.json:
        atomic_write_json(args.json, record)
    if not args.quiet:
        print_table(results)
        if "figure" in record:
            print(f"strain paths: {record['figure']}")
        print(f"total wall time {record['wall_time_s']:.1f} s")
    return 0 if all(r.passed() for r in results) else 1


def _cmd_speed_accuracy(args) -> int:
    from ..plots.studies import plot_speed_accuracy
    from ..reports import fresh_folder, remove_if_empty
    from .study import speed_accuracy
    fresh = None
    if args.out is None:
        fresh = fresh_folder("speed-accuracy")
        args.out = str(fresh)
    if not args.quiet:
        print(f"writing to {args.out}", flush=True)
    try:
        data = speed_accuracy(args.out, particles=args.particles, seed=args.seed,
                              quick=args.quick, figures=plot_speed_accuracy)
    except BaseException:
        remove_if_empty(fresh)
        raise
    if not args.quiet:
        for row in data["composition"]:
            print(f"k={row['analyze_every']:>6}  exact {row['multiplicative_error']:.2e}  "
                  f"additive {row['additive_error']:.2e}  {row['wall_time_s']:.1f} s")
        for row in data["quasistatic"]:
            print(f"rate={row['rate']:.0e}  mismatch {row['median_stress_mismatch']:.2e}  "
                  f"I {row['inertial_number']:.2e}  {row['wall_time_s']:.1f} s")
        print(f"wrote {args.out}/composition.{{csv,png}} and quasistatic.{{csv,png}}")
    return 0


def print_table(results) -> None:
    """The verification table of protocol results, one line each (PASS / FAIL)."""
    head = (f"{'protocol':<14}{'N':>6}{'incr':>6}{'incr err':>11}{'total err':>11}"
            f"{'vs virial':>11}{'int-bnd':>10}{'(19)-(15)':>11}{'I':>9}{'time s':>8}  result")
    print(head)
    for r in results:
        d = r.summary()
        print(f"{d['protocol']:<14}{d['n_particles']:>6}{d['n_increments']:>6}"
              f"{_num(d['max_increment_error'], 11)}{_num(d['total_strain_error'], 11)}"
              f"{_num(d['stress_vs_lammps_virial'], 11)}"
              f"{_num(d['stress_internal_vs_boundary'], 10)}"
              f"{_num(d['internal_vs_boundary_form'], 11)}{_num(d['inertial_number'], 9, 1)}"
              f"{d['wall_time_s']:>8.1f}  {'PASS' if d['passed'] else 'FAIL'}")
        if "wall_slip" in d:
            print(f"{'':<14}walls: boundary vertices move with the box (micro vs box above); "
                  f"wall slip (particle-following kinematics minus box) "
                  f"{_num(d['wall_slip'], 0)}")
        for key, why in d.get("undefined", {}).items():
            print(f"{'':<14}{key}: undefined: {why}")
        failed = d.get("failed_frames") or []
        if failed:
            # the numbers above cover the frames that worked; say how many did not
            print(f"{'':<14}{len(failed)} of {d['n_frames'] + len(failed)} frame(s) failed "
                  f"(first at step {failed[0]['timestep']}: {failed[0]['error']}); listed in "
                  "the JSON")


def _num(value, width: int, digits: int = 2) -> str:
    """A metric for the table; '-' where it has no meaning (the JSON says why)."""
    if value is None or not math.isfinite(value):
        return f"{'-':>{width}}"
    return f"{value:>{width}.{digits}e}"


__all__ = ["PROTOCOL_NAMES", "RUN_FILES", "RUN_OUTPUTS", "register", "write_run", "print_table"]
