"""Command line: ``dem-strain analyze | demo | ...``. A thin layer over the API.

Errors print one line (file, frame, problem) and exit non-zero; ``--debug`` shows the
traceback. Output files are written atomically, so a failed run leaves none behind.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings

from . import options as O
from .errors import DemStrainError, DemStrainWarning, InputError

EXIT_INPUT = 2


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """Help that shows every option's default: '(default: X)' is appended unless the help
    already says what happens by default (options whose default is None say it in words;
    flags default to off)."""

    def _get_help_string(self, action):
        text = action.help or ""
        default = action.default
        if (action.option_strings and default is not None and default is not False
                and default != argparse.SUPPRESS and "default" not in text):
            text += " (default: %(default)s)"
        return text


def _show_defaults(parser: argparse.ArgumentParser) -> None:
    """Give ``parser`` and every subcommand parser below it the DefaultsHelpFormatter."""
    parser.formatter_class = DefaultsHelpFormatter
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                _show_defaults(sub)


def _add_analyze(sub):
    p = sub.add_parser("analyze", help="stress and strain tensors of LAMMPS dumps",
                       description="Analyse a dump custom (particles) + dump local (contacts) "
                       "pair: per-frame stress (8)/(4), per-increment displacement gradient "
                       "(19)/(15), total deformation. Tension positive.")
    p.add_argument("--atoms", required=True, nargs="+", metavar="FILE",
                   help="dump custom: id x y (or xs ys / xu yu) [radius] [ix iy]; one or "
                   "more files, quoted globs ('atoms.*.dump') or folders, put in time order "
                   "by the timesteps inside (not by name)")
    p.add_argument("--contacts", required=True, nargs="+", metavar="FILE",
                   help="dump local: id1 id2 fx fy [dx dy]; files, globs or folders as "
                   "for --atoms")
    p.add_argument("--columns", default=None,
                   help="map our contact columns to yours, e.g. "
                   "id1=c_pr[1],id2=c_pr[2],fx=fnx+ftx,fy=fny+fty,dx=dx,dy=dy (default: "
                   "columns named id1 id2 fx fy [dx dy])")
    p.add_argument("--walls", default=None, metavar="xlo=ID,xhi=ID,ylo=ID,yhi=ID",
                   help="the assembly is bounded by four walls: the IDs of the fix "
                   "wall/gran(/region) ... contacts whose per-atom arrays f_ID[1..8] the atoms "
                   "dump holds (each wall located in every frame from its contact points); "
                   "'box': walls on the faces of the dump's box (refused when the wall "
                   "contacts are not on them; default: no walls)")
    p.add_argument("--wall-kinematics", default="box", choices=["box", "particle"],
                   help="walls: boundary vertices move with the wall box (default: micro = "
                   "box, the paper's test) or wall-contact points follow their particles "
                   "along the walls; each increment reports the wall slip either way")
    p.add_argument("--non-touching", default="drop", choices=["drop", "keep", "error"],
                   help="contact rows of pairs that do not touch (zero force, centre distance "
                   "> r1 + r2: computes written without 'cutoff radius'): drop them with one "
                   "warning, keep them as contacts, or refuse the dump")
    p.add_argument("--method", default="fast", choices=["fast", "reference"],
                   help="tessellation: vectorised 'fast' or the networkx/shapely 'reference'")
    O.add_common_timesteps(p)
    p.add_argument("--json", default=None, help="output JSON file, written atomically; "
                   "'-': standard output, once the analysis is complete (the summary then "
                   "goes to stderr) (default: none; give --json and/or --csv)")
    p.add_argument("--csv", default=None, metavar="DIR",
                   help="also write DIR/frames.csv, DIR/increments.csv, DIR/contacts.csv "
                   "(per contact and increment: ids, l, h, f, dl, non-affine dl) and "
                   "DIR/particles.csv (per particle and increment: local displacement "
                   "gradient, the area-weighted mean of its polygons), atomically "
                   "(default: none)")
    g = p.add_argument_group("parallel (every backend gives the serial result bit for bit)")
    g.add_argument("--workers", type=int, default=1, metavar="N",
                   help="processes on this machine (default 1: this process); with "
                   "--backend dask and no --scheduler, the workers of a local cluster")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a running Dask scheduler, e.g. tcp://10.0.0.1:8786 (its workers "
                   "must see the dump files unless they are gzipped or piped; default: "
                   "none)")
    g.add_argument("--backend", default=None,
                   choices=["serial", "multiprocessing", "dask", "mpi"],
                   help="default: serial for --workers 1, multiprocessing for more, dask "
                   "with --scheduler; mpi under 'mpiexec -n N' (rank 0 writes)")
    g.add_argument("--chunk", type=int, default=None, metavar="K",
                   help="increments per chunk of work (default: about two chunks per "
                   "worker, at most 32)")
    p.set_defaults(func=_cmd_analyze, json_stdout=True)


def _backend(args) -> str:
    if args.workers < 1:
        raise InputError(f"--workers must be at least 1, got {args.workers}")
    if args.backend is not None:
        if args.scheduler is not None and args.backend != "dask":
            raise InputError(f"--scheduler is a Dask scheduler; it does not go with "
                             f"--backend {args.backend}")
        return args.backend
    if args.scheduler is not None:
        return "dask"
    return "multiprocessing" if args.workers > 1 else "serial"


def _increment_csv(increment, inc) -> tuple[str, str]:
    """The contacts.csv and particles.csv rows of one increment, each with its header line
    (module level: the parallel backends run it in the worker that has the increment)."""
    from .local import contacts_table, local_strain
    from .reports import csv_text
    out = []
    for table in (contacts_table(increment.network, increment),
                  local_strain(increment).particles_table()):
        table.insert(0, "to", inc.end)
        table.insert(0, "from", inc.start)
        out.append(csv_text(table))
    return out[0], out[1]


def _cmd_analyze(args) -> int:
    from contextlib import ExitStack
    from pathlib import Path

    from . import interrupts
    from .api import analyze
    from .interrupts import deferred
    from .reports import STDOUT, OutputSet, csv_text, format_tensor, strict_json
    from .trajectory import TrajectoryResult
    if args.json is None and args.csv is None:
        raise InputError("analyze writes its results to --json FILE and/or --csv DIR; "
                         "give at least one")
    backend = _backend(args)
    if backend == "mpi":
        from .parallel import mpi_rank, mpi_worker
        if mpi_rank() != 0:  # rank 0 reads the headers, hands out the chunks and writes
            mpi_worker()
            return 0
    t0 = time.perf_counter()
    # every output is a temporary file until all are complete; then all are renamed
    with ExitStack() as late, OutputSet() as outputs:
        finished = TrajectoryResult()  # every frame completed so far, for an interruption
        pending: list = []
        first = [True]

        def on_frame(frame, inc):
            # a frame counts as finished once its CSV rows are written, whole (a signal
            # waits until they are out), so an interrupted run's tables agree with its JSON
            with deferred():
                for contacts_csv, particles_csv in pending:
                    for out, text in ((fh, contacts_csv), (fp, particles_csv)):
                        out.write(text if first[0] else text[text.index("\n") + 1:])
                    first[0] = False
                pending.clear()
                finished.frames.append(frame)
                if inc is not None:
                    finished.increments.append(inc)
        if args.csv is not None:
            csv_dir = Path(args.csv)
            # streamed increment by increment: one network in memory
            fh = outputs.open(csv_dir / "contacts.csv", what="--csv")
            fp = outputs.open(csv_dir / "particles.csv", what="--csv")
        interrupted = None
        try:
            # the CSV rows of an increment are made where the increment is (a worker under
            # a parallel backend) and written here in frame order
            result = analyze(args.atoms, args.contacts, columns=args.columns,
                             method=args.method, walls=args.walls, on_frame=on_frame,
                             progress=False if args.quiet else None, backend=backend,
                             n_workers=args.workers if backend != "mpi" else None,
                             client=args.scheduler, chunk_size=args.chunk,
                             increment_hook=None if args.csv is None else _increment_csv,
                             on_payload=pending.append,
                             wall_kinematics=args.wall_kinematics,
                             non_touching=args.non_touching,
                             timesteps=O.timesteps(args))
        except KeyboardInterrupt as exc:
            if not finished.frames:
                raise
            interrupted = exc  # keep every finished frame: the outputs below hold them
            result = finished
        # a second signal waits until the outputs are complete (a second or so)
        late.enter_context(deferred())
        data = result.as_dict()
        data["wall_time_s"] = time.perf_counter() - t0
        if result.info:
            data["parallel"] = {k: result.info.get(k) for k in
                                ("backend", "n_workers", "chunk_size", "start_s", "plan_s")}
        if interrupted is not None:
            data["interrupted"] = True
            data["signal"] = interrupts.signal_name(interrupted)
        if args.json is not None:
            out = outputs.open_stream(args.stdout) if args.json == STDOUT else \
                outputs.open(args.json, what="--json")
            out.write(strict_json(data))
        if args.csv is not None:
            if first[0]:  # no increment: header only, so the file's columns are still known
                fh.write("from,to,kind,id1,id2,lx,ly,hx,hy,fx,fy,dlx,dly,nax,nay\n")
                fp.write("from,to,id,x,y,t_xx,t_xy,t_yx,t_yy,volumetric,shear\n")
            for name, table in (("frames.csv", result.frames_table()),
                                ("increments.csv", result.increments_table())):
                outputs.open(csv_dir / name, what="--csv").write(csv_text(table))
    if not args.quiet:
        last = result.frames[-1]
        print(f"{len(result.frames)} frame(s), {len(result.increments)} increment(s); "
              f"last frame: {last.n_particles} particles, {last.n_contacts} contacts, "
              f"{last.n_rattlers} rattlers")
        print(format_tensor("stress (8)  ", last.stress))
        if result.increments:
            print(format_tensor("total F     ", result.deformation_gradient))
            gap = result.largest_micro_minus_box()
            if gap is not None and args.wall_kinematics == "box":
                # the physical check (29): (19) against the box's own deformation
                print(f"micro (19) vs box (29), every increment: largest |difference| "
                      f"{gap:.3g}, relative {result.largest_micro_minus_box(relative=True):.3g}")
        for out in (args.json, args.csv):
            if out is not None and out != STDOUT:  # the JSON on standard output says itself
                print(f"wrote {out}")
    if interrupted is not None:
        print(f"dem-strain: interrupted ({interrupts.signal_name(interrupted)}): wrote the "
              f"{len(result.frames)} finished frame(s)", file=sys.stderr)
        return interrupts.exit_code(interrupted)
    return 0


def _add_bond(sub):
    p = sub.add_parser("bond", help="a bonded LAMMPS data file from one frame of any packing",
                       description="Write one frame's contacts (and, with --gap, every pair "
                       "whose surfaces are at most G apart) as bonds of a LAMMPS data file "
                       "(atom_style bpm/sphere, Bonds), keeping the periodic cell and the "
                       "image of every bond exactly; 'dem-strain moduli --data' and plain "
                       "'lmp' (read_data) read it.")
    p.add_argument("--atoms", required=True, nargs="+", metavar="FILE",
                   help="dump custom with radius (files, quoted globs or folders, as for "
                   "analyze)")
    p.add_argument("--contacts", required=True, nargs="+", metavar="FILE",
                   help="dump local of the same run")
    p.add_argument("--columns", default=None, help="contact column map (as in analyze; "
                   "default: columns named id1 id2 fx fy [dx dy])")
    p.add_argument("--frame", type=O.integer(-10**9, 10**9), default=0,
                   help="frame index in time order (negative counts from the end)")
    p.add_argument("--gap", type=O.number(0.0, 1e300), default=None, metavar="G",
                   help="also bond every pair whose surface gap |l| - r1 - r2 is at most G "
                   "(>= 0; default: the contacts only)")
    p.add_argument("--density", type=O.number(0.0, 1e300, lo_open=True), default=1.0,
                   help="density column of the data file (> 0; the moduli do not depend "
                   "on it)")
    p.add_argument("--out", required=True, help="output data file (written atomically)")
    p.set_defaults(func=_cmd_bond)


def _cmd_bond(args) -> int:
    from collections import deque

    from .moduli.bonding import bonded_snapshot, write_bonded_data
    from .readers import read_snapshots
    frames = read_snapshots(args.atoms, args.contacts, columns=args.columns)
    k, n, snap = args.frame, 0, None
    if k >= 0:
        for n, s in enumerate(frames, start=1):
            if n - 1 == k:
                snap = s
                break
    else:
        tail = deque(frames, maxlen=-k)
        n = len(tail)
        snap = tail[0] if len(tail) == -k else None
    if snap is None:
        raise InputError(f"no frame {k}: the dumps have {'only ' if k >= 0 else ''}{n} "
                         f"frame(s){' from the end' if k < 0 else ''}")
    bonded, counts = bonded_snapshot(snap, args.gap)
    if counts["gap_pairs"]:
        # pairs across a gap can cross the contacts: a valid BPM data file for LAMMPS, but
        # not a tessellation, which moduli and analyze need (they refused it, the message
        # then about faces that wrap, not about the gap)
        from .errors import NetworkError
        from .network import ContactNetwork
        try:
            ContactNetwork().compute(bonded)
        except NetworkError as exc:
            warnings.warn(f"the {counts['gap_pairs']} pairs within --gap {args.gap:g} make "
                          f"the bonds a network that is not planar (bonds cross), so "
                          f"dem-strain moduli will refuse it ({exc}); a smaller --gap adds "
                          f"fewer", DemStrainWarning, stacklevel=1)
    write_bonded_data(args.out, bonded, density=args.density,
                      title=f"bonds of {snap.source}")
    if not args.quiet:
        extra = f" + {counts['gap_pairs']} pairs within gap {args.gap:g}" if args.gap else ""
        print(f"timestep {snap.timestep}: {snap.n_particles} atoms, {counts['bonds']} bonds "
              f"({counts['contacts']} contacts{extra})")
        print(f"wrote {args.out}")
    return 0


def _add_demo(sub):
    p = sub.add_parser("demo", help="the paper's verification on the default 1001-disk scene",
                       description="Prepare 1001 disks, run biaxial, shear and walled biaxial "
                       "tests with in-situ analysis, print tensors and micro vs macro.")
    p.add_argument("--particles", type=O.integer(*O.PARTICLES), default=1001,
                   help=f"number of disks {O.span(*O.PARTICLES)}")
    p.add_argument("--strain", type=O.number(*O.STRAIN, lo_open=True), default=0.02,
                   help=f"strain of each protocol {O.span(*O.STRAIN, lo_open=True)}")
    p.add_argument("--out", default="out/demo",
                   help="folder for the prepared assembly, figure and records")
    p.set_defaults(func=_cmd_demo)


def _cmd_demo(args) -> int:
    from .demo import run_demo
    return run_demo(particles=args.particles, out=args.out, quiet=args.quiet,
                    strain=args.strain)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dem-strain",
        description="Micromechanical stress and strain of 2D granular assemblies "
                    "(Kruyt & Rothenburg 1996) from LAMMPS.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    parser.add_argument("--quiet", action="store_true", help="print nothing but errors and warnings")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_analyze(sub)
    _add_bond(sub)
    _add_demo(sub)
    study = sub.add_parser("study", help="parameter studies that write figures and CSV")
    studies = study.add_subparsers(dest="study", required=True)
    # Each layer registers its own commands: protocols (run, verify, study speed-accuracy),
    # moduli (moduli, study moduli), plots (plot), bench (bench), methods (compare).
    from .bench.cli import register as register_bench
    from .methods.cli import register as register_methods
    from .moduli.cli import register as register_moduli
    from .plots.cli import register as register_plots
    from .protocols.cli import register as register_protocols
    for register in (register_protocols, register_moduli, register_plots, register_bench,
                     register_methods):
        register(sub, studies)
    _show_defaults(parser)
    return parser


# Options naming files a command reads; no output may replace one of them.
INPUT_OPTIONS = ("atoms", "contacts", "data", "restart")
CSV_NAMES = ("frames.csv", "increments.csv", "contacts.csv", "particles.csv")


def check_files(args) -> None:
    """Before any work: register the inputs, and refuse an output that is an input, a
    folder, a socket or a block device (reports.check_output), naming the option."""
    import os
    from pathlib import Path

    from .errors import one_line
    from .reports import STDOUT, check_output, protect_inputs
    protect_inputs({f"--{k}": getattr(args, k) for k in INPUT_OPTIONS
                    if getattr(args, k, None) is not None})
    json_out = getattr(args, "json", None)
    if json_out == STDOUT:
        if not getattr(args, "json_stdout", False):
            raise InputError(f"--json -: {args.command} writes its JSON to a file only (not "
                             "to standard output); give a file name")
    elif json_out is not None:
        check_output(json_out, "--json")
    if getattr(args, "csv", None) is not None:
        csv_names = getattr(args, "csv_names", CSV_NAMES)  # the files this command writes
        folder = Path(args.csv)
        if str(args.csv) == "":
            raise InputError("--csv: the folder name is empty")
        if folder.exists() and not folder.is_dir():
            raise InputError("--csv must name a folder, not a file", file=str(folder))
        for name in csv_names:
            check_output(folder / name, "--csv")
        if json_out is not None and json_out != STDOUT:
            # else the first output opened makes the path the other one then cannot be
            # (a folder for --csv, a file for --json), and the error names only one
            target = os.path.realpath(json_out)
            same = [name for name in csv_names if os.path.realpath(folder / name) == target]
            if same or target == os.path.realpath(folder):
                what = f"the --csv folder's {same[0]}" if same else "the --csv folder"
                raise InputError(f"--json is {what}: the two outputs name the same path; "
                                 "give each its own", file=one_line(os.fspath(json_out)))
    out = getattr(args, "out", None)
    if isinstance(out, list):  # plot: figure files
        for path in out:
            check_output(path, "--out")
    elif out is not None and getattr(args, "command", None) == "bond":
        check_output(out, "--out")
    elif out is not None and getattr(args, "command", None) == "run":
        folder = Path(out)
        if str(out) == "":
            raise InputError("--out: the folder name is empty")
        if folder.exists() and not folder.is_dir():
            raise InputError("--out must name a folder, not a file", file=str(folder))
        from .protocols.cli import RUN_OUTPUTS
        for name in RUN_OUTPUTS:
            check_output(folder / name, "--out")


class _StdoutGuard:
    """sys.stdout that swallows a broken pipe (``dem-strain ... | head``): the command
    finishes and writes its files; main says once that output was lost."""

    def __init__(self, stream):
        self._stream = stream
        self.broken = False

    def write(self, text):
        if self.broken:
            return len(text)
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            self.broken = True
            return len(text)

    def flush(self):
        if not self.broken:
            try:
                self._stream.flush()
            except BrokenPipeError:
                self.broken = True

    def __getattr__(self, name):
        return getattr(self._stream, name)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Our warnings as one line on stderr, like our errors; others as Python prints them."""
    if issubclass(category, DemStrainWarning):
        print(f"dem-strain: warning: {message}", file=sys.stderr)
    else:
        _python_showwarning(message, category, filename, lineno, file, line)


_python_showwarning = warnings.showwarning


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    with warnings.catch_warnings():
        warnings.simplefilter("always", DemStrainWarning)  # each is raised once per read
        warnings.showwarning = _show_warning
        return _run(args)


def _run(args) -> int:
    from . import interrupts
    from .reports import STDOUT, clear_inputs
    # SIGINT and SIGTERM raise Interrupted (a KeyboardInterrupt): every command keeps what
    # it finished and exits 130 / 143 (dem_strain.interrupts)
    handlers = interrupts.install()
    real_stdout = sys.stdout
    guard = sys.stdout = _StdoutGuard(real_stdout)
    try:
        check_files(args)
        if getattr(args, "json", None) == STDOUT:
            # standard output carries the JSON alone (written once complete): every
            # other line the command prints goes to stderr
            args.stdout, sys.stdout = guard, sys.stderr
        return args.func(args)
    except DemStrainError as err:
        if args.debug:
            raise
        print(f"dem-strain: error: {err}", file=sys.stderr)
        return EXIT_INPUT
    except OSError as err:  # an output path that cannot be written (a folder, no such dir)
        if args.debug:
            raise
        from .errors import one_line
        name = err.filename2 or err.filename  # a rename's target, not the temporary file
        where = f"{one_line(str(name))}: " if name else ""
        print(f"dem-strain: error: {where}{err.strerror or err}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt as exc:
        print(f"dem-strain: interrupted ({interrupts.signal_name(exc)})", file=sys.stderr)
        return interrupts.exit_code(exc)
    finally:
        interrupts.restore(handlers)
        clear_inputs()
        try:
            guard.flush()
        finally:
            sys.stdout = real_stdout
        if guard.broken:
            print("dem-strain: standard output was closed early (broken pipe); files were "
                  "written as usual", file=sys.stderr)
            _silence_stdout()


def _silence_stdout() -> None:
    """After a broken pipe, point fd 1 at /dev/null so the interpreter's final flush does
    not print a second error."""
    import os
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


__all__ = ["EXIT_INPUT", "build_parser", "main"]


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
