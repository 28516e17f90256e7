"""CLI commands of the moduli package (registered by dem_strain.cli).

    dem-strain moduli --data FILE --kn KN --kt KT [--solver linear|lammps|theory]
                      [--rotations [--contact-point radius|midpoint]] --json OUT
    dem-strain study moduli [--gammas ...] [--lambdas ...] [--particles N] [--out docs/moduli]
"""

from __future__ import annotations

from .. import options as O


def register(sub, studies) -> None:
    """Add ``moduli`` to the top-level subparsers and ``moduli`` to the ``study`` ones.

    Each parser sets ``func=callable(args) -> int`` (exit code); raise DemStrainError
    subclasses for bad input (the CLI prints them as one line and exits non-zero).
    """
    p = sub.add_parser(
        "moduli", help="elastic moduli K, G of a bonded disk network (non-rotating or rotating)",
        description="Bulk and shear moduli (Kruyt & Rothenburg 1996, eqs. 33-35) of the "
        "bonded network in a LAMMPS data file (Atoms + Bonds; periodic cell; rattlers "
        "allowed), with the contact law (31),(32), by an exact sparse linear solve, by "
        "LAMMPS (bond_style bpm/rotational, rotations frozen, or integrated with "
        "--rotations) or by the heuristic theory (52),(53); the theory (46)-(55) is always "
        "reported alongside.")
    p.add_argument("--data", required=True, help="LAMMPS data file with Atoms and Bonds")
    p.add_argument("--kn", type=float, required=True,
                   help="normal bond stiffness k_n (range [1e-100, 1e+100])")
    p.add_argument("--kt", type=float, required=True,
                   help="tangential bond stiffness k_t (0, or range [1e-100, 1e+100])")
    p.add_argument("--solver", default="linear", choices=["linear", "lammps", "theory"],
                   help="exact sparse linear solve, LAMMPS relaxation, or the heuristic "
                   "theory")
    p.add_argument("--json", required=True, help="output JSON file (written atomically)")
    p.add_argument("--no-floppy", action="store_true",
                   help="do not count floppy modes (dense eigenvalues; large networks)")
    p.add_argument("--eps", type=O.number(0.0, 0.05, lo_open=True, hi_open=True),
                   default=None, help="lammps: strain amplitude (range (0, 0.05); default 1e-6 for k_t = 0, else "
                   "min(1e-3, max(1e-5, 1.5e-6 lambda / rtol)))")
    p.add_argument("--rtol", type=O.number(0.0, 1.0, lo_open=True), default=None,
                   help="lammps: (range (0, 1]) stop relaxing at max |F| < rtol k_n eps l0 (default 1e-6 "
                   "for k_t = 0 or with --rotations, else 1e-4)")
    p.add_argument("--steps", type=O.integer(*O.EVERY), default=200000,
                   help=f"lammps: step budget per load {O.span(*O.EVERY)}")
    p.add_argument("--rotations", action="store_true",
                   help="rotating disks (3 degrees of freedom each): the bond acts at the "
                   "contact point, f_t = k_t (t.du - (a_p w_p + a_q w_q)); lammps integrates "
                   "the rotations (bpm/rotational, nve/bpm/sphere)")
    p.add_argument("--contact-point", choices=["radius", "midpoint"], default=None,
                   help="with --rotations: where the bond acts, in proportion to the radii "
                   "(linear default) or at the midpoint (bpm/rotational's law; lammps)")
    p.set_defaults(func=_cmd_moduli)

    s = studies.add_parser(
        "moduli", help="sweep gamma and lambda; the paper's Figs. 3-8, failure and speed charts",
        description="Builds jammed bonded assemblies, sweeps the coordination number gamma "
        "and lambda = k_t/k_n with the linear and LAMMPS solvers and the theory, writes CSV, "
        "PNG figures and a README comparison under --out.")
    s.add_argument("--gammas", type=O.number(2.0, 12.0, lo_open=True), nargs="+",
                   default=None, help="coordination numbers (range (2, 12]; default: the study's sweep, "
                   "3.2 to 6)")
    s.add_argument("--lambdas", type=O.number(0.0, 100.0), nargs="+", default=None,
                   help="k_t / k_n (range [0, 100]; default: the study's sweep, 0 to 1)")
    s.add_argument("--particles", type=O.integer(10, 100_000), default=400,
                   help="disks per assembly (range [10, 100000])")
    s.add_argument("--packing-particles", type=O.integer(10, 100_000), default=None,
                   help="disks per packing of the packing-density table (Fig. 3) "
                   "(default: --particles)")
    s.add_argument("--seeds", type=O.integer(1, 100), default=2,
                   help="packings per gamma (linear) (range [1, 100])")
    s.add_argument("--lammps-lambdas", type=O.number(0.0, 100.0), nargs="+", default=None,
                   help="lambdas also run with LAMMPS (default: 0 0.1 0.5 1)")
    s.add_argument("--lammps-steps", type=O.integer(*O.EVERY), default=40000,
                   help="LAMMPS step budget per load in the sweep")
    s.add_argument("--no-lammps", action="store_true", help="linear and theory only")
    s.add_argument("--out", default=None, help="output folder (default: a new folder "
                   "./moduli-study-<UTC date-time>, printed; never the committed docs/)")
    s.add_argument("--replot", action="store_true",
                   help="only redraw figures and README from the CSV under --out (which "
                   "--replot needs)")
    s.set_defaults(func=_cmd_study)

    r = studies.add_parser(
        "moduli-rotating", help="bonded disks that rotate: K, G with and without rotations",
        description="The same jammed bonded assemblies as 'study moduli', solved with and "
        "without particle rotations (3 dof per disk, bond at the radius-proportional "
        "point), LAMMPS with rotations integrated on a subset; writes rotating_sweep.csv, "
        "ROTATING.md and figures figR1-figR5 under --out.")
    r.add_argument("--gammas", type=float, nargs="+", default=None,
                   help="coordination numbers (default: the study's sweep)")
    r.add_argument("--lambdas", type=float, nargs="+", default=None,
                   help="k_t / k_n values (default: the study's sweep)")
    r.add_argument("--particles", type=int, default=400, help="disks per assembly")
    r.add_argument("--seeds", type=int, default=1, help="packings per gamma")
    r.add_argument("--lammps-lambdas", type=float, nargs="+", default=None,
                   help="lambdas also run with LAMMPS (default: the study's subset)")
    r.add_argument("--lammps-gammas", type=float, nargs="+", default=None,
                   help="gammas also run with LAMMPS (default: the study's subset)")
    r.add_argument("--lammps-steps", type=int, default=40000,
                   help="LAMMPS step budget per load")
    r.add_argument("--lammps-rtol", type=O.number(0.0, 1.0, lo_open=True), default=None,
                   help="LAMMPS residual tolerance, in units of k_n e l0 (default: the "
                   "solver's with rotations, 1e-6; 1e-4 leaves 1 %% to 40 %% in G near "
                   "gamma = 3)")
    r.add_argument("--no-lammps", action="store_true", help="linear solves only")
    r.add_argument("--out", default=None, help="output folder (default: a new folder "
                   "./moduli-rotating-<UTC date-time>, printed; never the committed docs/)")
    r.add_argument("--replot", action="store_true",
                   help="only redraw figures and ROTATING.md from the CSV under --out")
    r.set_defaults(func=_cmd_rotating_study)


def _cmd_moduli(args) -> int:
    from ..reports import atomic_write_json
    from .api import compute_moduli
    opts = {"eps": args.eps, "rtol": args.rtol, "steps": args.steps}
    data = compute_moduli(args.data, args.kn, args.kt, solver=args.solver,
                          count_floppy=not args.no_floppy, lammps_options=opts,
                          rotations=args.rotations, contact_point=args.contact_point)
    atomic_write_json(args.json, data)
    if not getattr(args, "quiet", False):
        fl = data["floppy_modes"]
        rot = f" (rotating disks, contact point {data['contact_point']})" if args.rotations \
            else ""
        print(f"{args.solver}{rot}: K = {data['K']:.10g}  G = {data['G']:.10g}  status "
              f"{data['status']}  gamma {data['gamma']:.4f}  floppy modes "
              f"{'-' if fl is None else fl}  ({data['wall_time_s']:.3g} s)")
        h = data["theory"]["heuristic"]
        print(f"heuristic (52),(53) measured: K = {h['measured']['K']:.6g} G = "
              f"{h['measured']['G']:.6g};  (54),(55): K = {h['idealised']['K']:.6g} "
              f"G = {h['idealised']['G']:.6g}")
        if not h["in_range"]:
            print(f"note: gamma {data['gamma']:.4f} is outside 4 <= gamma <= 6, where the "
                  "heuristic (52)-(55) holds: its numbers are extrapolations")
        print(f"wrote {args.json}")
    return 0


def _study_folder(args, name: str):
    """Both studies' output folder: ``--out``, or a new ``./NAME-<UTC date-time>`` (printed)
    that is returned so that a refused study can remove it; ``--replot`` needs ``--out``."""
    from ..errors import InputError
    from ..reports import fresh_folder
    if args.out is not None:
        if not args.replot and not getattr(args, "quiet", False):
            print(f"writing to {args.out}", flush=True)
        return None
    if args.replot:
        raise InputError("--replot redraws an existing study: give its folder with --out")
    fresh = fresh_folder(name)
    args.out = str(fresh)
    if not getattr(args, "quiet", False):
        print(f"writing to {args.out}", flush=True)
    return fresh


def _cmd_study(args) -> int:
    from ..plots.moduli import draw_moduli_figures
    from ..reports import remove_if_empty
    from .study import replot, run_study
    fresh = _study_folder(args, "moduli-study")
    if args.replot:
        return replot(args.out, quiet=getattr(args, "quiet", False),
                      figures=draw_moduli_figures)
    try:
        return run_study(gammas=args.gammas, lambdas=args.lambdas, particles=args.particles,
                         seeds=args.seeds, lammps_lambdas=args.lammps_lambdas,
                         lammps_steps=args.lammps_steps, use_lammps=not args.no_lammps,
                         packing_particles=args.packing_particles,
                         out=args.out, quiet=getattr(args, "quiet", False),
                         figures=draw_moduli_figures)
    except BaseException:
        remove_if_empty(fresh)  # a refused study leaves no empty folder behind
        raise


def _cmd_rotating_study(args) -> int:
    from ..plots.moduli_rotating import draw_rotating
    from ..reports import remove_if_empty
    from .rotating_study import run_rotating_study
    fresh = _study_folder(args, "moduli-rotating")
    try:
        df = run_rotating_study(gammas=args.gammas, lambdas=args.lambdas,
                                particles=args.particles, seeds=args.seeds,
                                lammps_lambdas=args.lammps_lambdas,
                                lammps_gammas=args.lammps_gammas,
                                lammps_steps=args.lammps_steps,
                                use_lammps=not args.no_lammps, out=args.out,
                                lammps_rtol=args.lammps_rtol,
                                quiet=getattr(args, "quiet", False), replot=args.replot)
    except BaseException:
        remove_if_empty(fresh)  # a refused study leaves no empty folder behind
        raise
    paths = draw_rotating(df, args.out)
    if not getattr(args, "quiet", False):
        print(f"wrote {args.out}/ROTATING.md and {len(paths)} figures")
    return 0


__all__ = ["register"]
