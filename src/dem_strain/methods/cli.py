"""``dem-strain compare``: every strain definition on the same increments of LAMMPS dumps."""

from __future__ import annotations

import sys

from .. import options
from .definitions import METHODS

CUTOFF = (0.0, 1.0e6)     # a neighbour distance, in the dump's length unit


def register(sub, studies=None) -> None:
    p = sub.add_parser(
        "compare", help="strain definitions side by side on the same increments",
        description="Run several micromechanical strain definitions on every increment of a "
        "dump custom + dump local pair and compare each with the boundary's deformation "
        "(periodic: the cell's F1 F0^-1 - I; walls: the wall box). Methods: "
        + ", ".join(METHODS) + ". A method that cannot give a number on an increment is "
        "reported as refused, with the reason.")
    p.add_argument("--atoms", required=True, help="dump custom: id x y [radius] [ix iy]")
    p.add_argument("--contacts", required=True, help="dump local: id1 id2 fx fy [dx dy]")
    p.add_argument("--columns", default=None, help="map our contact columns to yours "
                   "(as for analyze; default: columns named id1 id2 fx fy [dx dy])")
    p.add_argument("--walls", default=None, metavar="xlo=ID,xhi=ID,ylo=ID,yhi=ID",
                   help="the assembly is bounded by four walls: the IDs of the fix "
                   "wall/gran(/region) ... contacts in the atoms dump, or 'box': walls on "
                   "the faces of the dump's box (as for analyze; default: no walls)")
    options.add_common_timesteps(p)
    p.add_argument("--methods", default=None, metavar="LIST",
                   help="comma-separated method names (default: all)")
    p.add_argument("--every", type=options.integer(*options.EVERY), default=1, metavar="K",
                   help="increments between every K-th frame (default 1) "
                   + options.span(*options.EVERY))
    p.add_argument("--cutoff", type=options.number(*CUTOFF, lo_open=True), default=None,
                   help="falk-langer neighbour cutoff (default 1.5 mean diameters) "
                   + options.span(*CUTOFF, lo_open=True))
    p.add_argument("--json", default=None, help="output JSON, written atomically; '-': "
                   "standard output, once every increment is done (the summary then goes "
                   "to stderr) (default: none; give --json and/or --csv)")
    p.add_argument("--csv", default=None, metavar="DIR",
                   help="also write DIR/increments.csv (one row per method and increment) "
                   "and DIR/methods.csv (one row per method) (default: none)")
    p.set_defaults(func=_cmd_compare, json_stdout=True, csv_names=COMPARE_CSV)
    if studies is not None:
        s = studies.add_parser(
            "strain-methods", help="strain definitions: accuracy against cost, subregions, "
            "failures (LAMMPS runs; docs/strain-methods)",
            description="Run biaxial and shear (and the failure cases) through LAMMPS, "
            "compare every strain definition with the cell, and write CSV, JSON and "
            "figures into --out.")
        s.add_argument("--out", default=None, help="output folder (default: a new folder "
                       "./strain-methods-<UTC date-time>, printed; never the committed docs/)")
        s.add_argument("--work", default="out/strain-methods-work",
                       help="folder for the prepared assemblies and dumps (reused)")
        s.add_argument("--particles", type=options.integer(*options.PARTICLES), default=1001,
                       help="disks of the committed study (default 1001) "
                       + options.span(*options.PARTICLES))
        s.add_argument("--quick", action="store_true", help="a small version (tests)")
        s.set_defaults(func=_cmd_study)


def _cmd_study(args) -> int:
    from ..plots.strain_methods import draw_all
    from ..protocols.strain_methods import strain_methods_study
    from ..reports import fresh_folder, remove_if_empty
    fresh = None
    if args.out is None:
        fresh = fresh_folder("strain-methods")
        args.out = str(fresh)
    if not args.quiet:
        print(f"writing to {args.out}", flush=True)
    try:
        s = strain_methods_study(args.out, particles=args.particles, quick=args.quick,
                                 work=args.work, draw=draw_all)
    except BaseException:
        remove_if_empty(fresh)  # a refused study leaves no empty folder behind
        raise
    if not args.quiet:
        print(f"wrote {args.out} ({s['seconds']:.0f} s, LAMMPS {s['lammps_runs_seconds']:.0f} s)")
    return 0


# the files compare --csv DIR writes (checked before any work, written as one set)
COMPARE_CSV = ("increments.csv", "methods.csv")


def _cmd_compare(args) -> int:
    from pathlib import Path

    from ..errors import InputError
    from ..reports import STDOUT, OutputSet, csv_text, strict_json
    from .compare import compare, parse_methods
    if args.json is None and args.csv is None:
        raise InputError("compare writes its results to --json FILE and/or --csv DIR; "
                         "give at least one")
    names = parse_methods(args.methods)     # before reading anything
    result = compare(args.atoms, args.contacts, names, args.columns, walls=args.walls,
                     every=args.every, cutoff=args.cutoff,
                     timesteps=options.timesteps(args))
    data = result.as_dict()
    # the JSON and the CSVs appear together or not at all (standard output last)
    with OutputSet() as outputs:
        if args.json is not None:
            out = (outputs.open_stream(args.stdout) if args.json == STDOUT
                   else outputs.open(args.json, what="--json"))
            out.write(strict_json(data))
        if args.csv is not None:
            for name, table in zip(COMPARE_CSV, (result.table(), result.summary())):
                outputs.open(Path(args.csv) / name, what="--csv").write(csv_text(table))
    for name in names:
        refused = result.refusals(name)
        if refused:
            print(f"dem-strain: {name} refused {len(refused)} of {len(result.increments)} "
                  f"increment(s): {refused[0]}", file=sys.stderr)
    if not args.quiet:
        print(f"{len(result.increments)} increment(s), {result.n_particles} particles; "
              f"reference: {result.reference_kind}")
        print(f"{'method':18s} {'max error':>10s} {'median':>10s} {'total F':>10s} "
              f"{'s/incr':>9s} refused")
        for name, m in data["methods"].items():
            def f(x):
                return f"{x:10.2e}" if x is not None else f"{'-':>10s}"
            print(f"{name:18s} {f(m['max_error'])} {f(m['median_error'])} "
                  f"{f(m['total_error'])} {m['seconds_per_increment']:9.4f} {m['refused']}")
        for out in (args.json, args.csv):
            if out is not None and out != STDOUT:  # the JSON on standard output says itself
                print(f"wrote {out}")
    return 0


__all__ = ["register"]
