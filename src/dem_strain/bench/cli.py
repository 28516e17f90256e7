"""CLI commands of this layer (registered by dem_strain.cli): ``dem-strain bench``."""

from __future__ import annotations

import json
import os
from pathlib import Path


def register(sub, studies) -> None:
    """Add this layer's subcommands to the top-level and ``study`` subparsers.

    Each parser sets ``func=callable(args) -> int``; bad input raises DemStrainError.
    """
    from . import SECTIONS
    p = sub.add_parser("bench", help="benchmarks: time and memory vs N, vs pandas, OVITO, "
                       "the reference path, in-situ LAMMPS and MPI",
                       description="Run the benchmarks (each in a child process) and write "
                       "docs/benchmarks.md with figures beside the JSON. Not a test: the "
                       "numbers are measurements, medians of 3 runs.")
    p.add_argument("--json", default="docs/bench/benchmarks.json",
                   help="results JSON (figures go beside it)")
    p.add_argument("--doc", default=None,
                   help="markdown report (default: benchmarks.md one folder above the JSON's "
                        "folder, i.e. docs/benchmarks.md)")
    p.add_argument("--quick", action="store_true", help="small sizes, a few minutes")
    p.add_argument("--only", default=None,
                   help=f"comma-separated sections to (re)run: {','.join(SECTIONS)}; the "
                        "others are kept from an existing JSON (default: all)")
    p.add_argument("--report-only", action="store_true",
                   help="rewrite the report and figures from the JSON, run nothing")
    p.set_defaults(func=_cmd_bench)


def _cmd_bench(args) -> int:
    from ..reports import atomic_write_json
    from .report import write
    from .runner import SECTIONS, run_all
    json_path = Path(args.json)
    doc = Path(args.doc) if args.doc else json_path.parent.parent / "benchmarks.md"
    previous = json.loads(json_path.read_text()) if json_path.exists() else None
    if args.report_only:
        if previous is None:
            from ..errors import InputError
            raise InputError("no results to report", file=str(json_path))
        results = previous
    else:
        sections = SECTIONS if args.only is None else tuple(
            s.strip() for s in args.only.split(",") if s.strip())
        unknown = [s for s in sections if s not in SECTIONS]
        if unknown:
            from ..errors import InputError
            raise InputError(f"unknown bench section(s) {', '.join(unknown)}; use "
                             f"{', '.join(SECTIONS)}")
        keep = previous if (args.only and previous
                            and bool(previous.get("quick")) == args.quick) else None
        json_path.parent.mkdir(parents=True, exist_ok=True)
        results = run_all(quick=args.quick, sections=sections, previous=keep)
        atomic_write_json(os.fspath(json_path), results)
    write(results, json_path, doc)
    if not args.quiet:
        print(f"wrote {json_path} and {doc}")
    return 0


__all__ = ["register"]
