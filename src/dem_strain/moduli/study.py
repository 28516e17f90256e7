"""``dem-strain study moduli``: sweep gamma and lambda, reproduce the paper's Figs. 3-8 from
our own assemblies, chart where the methods fail and speed against accuracy.

Everything plotted is computed here, from assemblies built by :mod:`.assemblies`; the
figures are drawn by :mod:`dem_strain.plots.moduli`:

* ``packing_density.csv`` / ``fig3_packing_density.png``: contact coordination number and
  covered area fraction of jammed packings at several packing fractions, narrow (spread 0.2)
  and equal (spread 0) disks, against eq. (43);
* ``sweep.csv``: one row per (packing seed, gamma, lambda, solver) with K, G, status, floppy
  modes, relaxation steps, wall time and every theory value (measured and idealised
  geometry; discrete uniform-strain and uniform-stress moduli of the actual contacts);
* ``fig4_bulk_lambda0.5.png``, ``fig5_shear_lambda0.5.png``: K, G vs gamma at lambda 0.5
  with both bounds; ``fig6_shear_vs_lambda.png``: G vs lambda at gamma = 5.12;
  ``fig7_bulk_vs_gamma.png``, ``fig8_shear_vs_gamma.png``: K, G vs gamma for several lambda
  against (54), (55);
* ``fig_failure.png``: modulus, floppy modes per particle and LAMMPS relaxation length vs
  gamma near the rigidity threshold, several lambda;
* ``speed_accuracy.csv`` / ``fig_speed_accuracy.png``: error against the linear solve vs
  wall time for the theory, the linear solve and LAMMPS at several relaxation lengths;
* ``README.md``: the numbers that compare with the paper's statements.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..reports import atomic_write_text
from . import theory
from .assemblies import jammed_packing, make_assembly
from .linear import BondNetwork, affine_scale, solve_linear

DEFAULT_GAMMAS = (3.0, 3.25, 3.5, 3.75, 3.9, 4.0, 4.1, 4.25, 4.5, 4.75, 5.0, 5.12, 5.25,
                  5.5, 5.75, 6.0)
DEFAULT_LAMBDAS = (0.0, 0.05, 0.1, 0.25, 0.5, 0.75, 1.0)
DEFAULT_LAMMPS_LAMBDAS = (0.0, 0.1, 0.5, 1.0)
PACKING_PHIS = (0.84, 0.85, 0.86, 0.88, 0.90, 0.93, 0.96)
PHI = 0.86          # packing fraction of the sweep's packings
# how the LAMMPS rows' stress was measured (study.json may name an older method)
VIRIAL = "stress from LAMMPS's own bond virial, central differences at +-e"
KN = 1.0


def say(quiet, *a):
    """Progress line on stdout unless ``quiet`` (both studies)."""
    if not quiet:
        print(*a, flush=True)


def write_csv(path: Path, df) -> None:
    """A study table, written whole (both studies)."""
    atomic_write_text(path, df.to_csv(index=False, float_format="%.10g"))


def sweep_networks(n: int, gammas, seeds: int):
    """The bonded networks both studies solve: for each packing seed one jammed packing of
    ``n`` disks at packing fraction PHI (:func:`.assemblies.jammed_packing`), thinned to
    each gamma (:func:`.assemblies.make_assembly`). Yields (seed, packing, gamma, assembly,
    snapshot, BondNetwork)."""
    for seed in range(seeds):
        pk = jammed_packing(n, phi=PHI, seed=seed)
        for gamma in gammas:
            a = make_assembly(0, gamma, packing=pk)
            snap = a.snapshot()
            yield seed, pk, gamma, a, snap, BondNetwork.from_snapshot(snap)


def sweep_args(particles: int, seeds: int, gammas, lambdas, lammps_lambdas) -> str:
    """The command-line words that both studies' sweeps share (for the recorded command)."""
    return (f"--particles {particles} --seeds {seeds} --gammas {' '.join(map(str, gammas))} "
            f"--lambdas {' '.join(map(str, lambdas))} --lammps-lambdas "
            f"{' '.join(map(str, lammps_lambdas))}")


# ---------------------------------------------------------------------------------------------
# data
# ---------------------------------------------------------------------------------------------

def packing_density_table(n: int, quiet: bool = False):
    """Jammed packings at several packing fractions: contact gamma and covered fraction."""
    import pandas as pd
    rows = []
    for spread in (0.2, 0.0):
        for phi in PACKING_PHIS:
            t0 = time.perf_counter()
            pk = jammed_packing(n, phi=phi, seed=100 + int(phi * 1000), spread=spread)
            g, ratt = pk.contact_coordination()
            cd = pk.contact_density() if g > 2 else {}
            rows.append({"spread": spread, "phi_nominal": phi,
                         "packing_density": pk.packing_density(), "gamma_contacts": g,
                         "rattlers": ratt, "n": n, "residual_force": pk.residual_force,
                         "eq43": theory.packing_density(g) if g > 2 else np.nan,
                         "eta_contact": cd.get("eta_contact", np.nan),
                         "overlap_mean": cd.get("overlap_mean", np.nan),
                         "overlap_max": cd.get("overlap_max", np.nan),
                         "wall_time_s": time.perf_counter() - t0})
            say(quiet, f"packing spread {spread} phi {phi}: gamma {g:.3f}, "
                       f"eta {rows[-1]['packing_density']:.4f}")
    return pd.DataFrame(rows)


def theory_columns(bn: BondNetwork, lam: float) -> dict:
    """Every theory value of a network at lambda: (39)-(42) geometry, the discrete
    uniform-strain (27) and uniform-stress (28) moduli of the actual contacts, and (46),
    (47), (50), (51), (52)-(55) with the measured and the idealised geometry."""
    geo = theory.measured_geometry(bn.network)
    pred = theory.predictions(geo, geo.gamma, KN, lam * KN)
    aff = theory.affine_moduli(bn.network, KN, lam * KN)
    low = theory.uniform_stress_moduli(bn.network, KN, lam * KN)
    out = {"m_s": geo.m_s, "l0": geo.l0, "h0": geo.h0, "ms_l0_h0": geo.identity_39,
           "h0_over_l0": geo.ratio_42, "tan_pi_over_gamma": theory.h0_over_l0(geo.gamma),
           "affine_scale": affine_scale(bn, KN),
           "K_aff": aff["K"], "G_aff": aff["G"], "K_ustress": low["K"], "G_ustress": low["G"]}
    for key, short in (("uniform_strain", "eps"), ("uniform_stress", "sig"),
                       ("heuristic", "heu")):
        for geom, g in (("measured", "meas"), ("idealised", "ideal")):
            out[f"K_{short}_{g}"] = pred[key][geom]["K"]
            out[f"G_{short}_{g}"] = pred[key][geom]["G"]
    return out


def sweep(n: int, gammas, lambdas, seeds: int, lammps_lambdas, lammps_steps: int,
          use_lammps: bool, workdir: Path, quiet: bool = False):
    """The gamma x lambda sweep: linear on every packing seed, LAMMPS on seed 0."""
    import pandas as pd
    rows = []
    eta = {}
    for seed, pk, gamma, a, snap, bn in sweep_networks(n, gammas, seeds):
        if seed not in eta:
            eta[seed] = pk.packing_density()
        base = {"seed": seed, "gamma_target": gamma, "gamma": bn.network.coordination,
                "n_particles": a.n_particles, "n_network": len(bn.rows),
                "n_bonds": a.n_bonds, "n_rattlers": bn.network.n_rattlers,
                "packing_density": eta[seed], "anisotropy": a.anisotropy(),
                "max_gap": a.info["max_gap"]}
        floppy = {}     # nullity of A is the nullity of C for every k_t > 0
        for lam in lambdas:
            th = theory_columns(bn, lam)
            r = solve_linear(snap, KN, lam * KN, network=bn,
                             count_floppy=(lam > 0) not in floppy)
            if r.floppy_modes is not None:
                floppy[lam > 0] = r.floppy_modes
            fm = floppy[lam > 0]
            rows.append({**base, "lambda": lam, "solver": "linear", "K": r.K, "G": r.G,
                         "G_35": r.G_35, "status": r.status,
                         "floppy_modes": fm, "steps_bulk": np.nan,
                         "steps_shear": np.nan, "residual": r.extra["residual"],
                         "wall_time_s": r.wall_time_s, **th})
            say(quiet, f"seed {seed} gamma {gamma:5.2f} lambda {lam:4.2f} linear: "
                       f"K {r.K:.5g} G {r.G:.5g} {r.status} floppy {fm} "
                       f"({r.wall_time_s:.2f} s)")
            if use_lammps and seed == 0 and any(abs(lam - x) < 1e-12
                                                for x in lammps_lambdas):
                from .lammps_solver import solve_lammps
                q = solve_lammps(snap, KN, lam * KN, steps=lammps_steps,
                                 workdir=workdir, count_floppy=False)
                rows.append({**base, "lambda": lam, "solver": "lammps", "K": q.K,
                             "G": q.G, "G_35": np.nan, "status": q.status,
                             "floppy_modes": fm,
                             "steps_bulk": q.extra["steps"]["bulk"],
                             "steps_shear": q.extra["steps"]["shear"],
                             "residual": max(q.extra["fmax_lammps"].values())
                             / q.extra["ftol"],
                             "eps": q.extra["eps"], "wall_time_s": q.wall_time_s, **th})
                say(quiet, f"    lammps: K {q.K:.5g} G {q.G:.5g} {q.status} steps "
                           f"{q.extra['steps']} ({q.wall_time_s:.1f} s)")
    return pd.DataFrame(rows)


def speed_accuracy(n: int, workdir: Path, quiet: bool = False, use_lammps: bool = True):
    """Error against the linear solve vs wall time, on two networks."""
    import pandas as pd
    rows = []
    pk = jammed_packing(n, phi=PHI, seed=0)
    for gamma, lam in ((5.0, 0.5), (4.25, 0.5), (4.5, 0.0)):
        a = make_assembly(0, gamma, packing=pk)
        snap = a.snapshot()
        t0 = time.perf_counter()
        ref = solve_linear(snap, KN, lam * KN, count_floppy=False)
        t_lin = time.perf_counter() - t0

        def add(method, K, G, wall, **kw):
            err = max(abs(K / ref.K - 1), abs(G / ref.G - 1))
            rows.append({"gamma": gamma, "lambda": lam, "method": method, "K": K, "G": G,
                         "error": err, "wall_time_s": wall, **kw})
            say(quiet, f"speed/accuracy gamma {gamma} lambda {lam} {method}: error "
                       f"{err:.3g} in {wall:.3g} s")

        add("linear", ref.K, ref.G, t_lin, residual=ref.extra["residual"])
        # theory: the tessellation (measured geometry) is part of its cost
        t0 = time.perf_counter()
        bn = BondNetwork.from_snapshot(snap)
        geo = theory.measured_geometry(bn.network)
        pred = theory.predictions(geo, geo.gamma, KN, lam * KN)
        t_th = time.perf_counter() - t0
        for key in ("heuristic", "uniform_strain", "uniform_stress"):
            add(f"theory {key} (measured)", pred[key]["measured"]["K"],
                pred[key]["measured"]["G"], t_th)
        t0 = time.perf_counter()
        p2 = theory.predictions(None, 2.0 * a.n_bonds / a.n_particles, KN, lam * KN)
        add("theory (54),(55) idealised", p2["heuristic"]["idealised"]["K"],
            p2["heuristic"]["idealised"]["G"], time.perf_counter() - t0)
        t0 = time.perf_counter()
        aff = theory.affine_moduli(bn.network, KN, lam * KN)
        add("discrete uniform strain", aff["K"], aff["G"], time.perf_counter() - t0 + t_th)
        if use_lammps:
            from .lammps_solver import solve_lammps
            for steps in (0, 100, 200, 400, 800, 1600, 3200, 6400):
                # a fixed relaxation length: the tolerance is never met, and no slack or
                # overdamping of the disks at the acos floor changes the dynamics
                q = solve_lammps(snap, KN, lam * KN, steps=steps, rtol=1e-12 if lam == 0
                                 else 1e-9, workdir=workdir, count_floppy=False,
                                 resolution_slack=False)
                add(f"lammps {steps} steps", q.K, q.G, q.wall_time_s, steps=steps,
                    status=q.status)
            q = solve_lammps(snap, KN, lam * KN, workdir=workdir, count_floppy=False)
            add("lammps converged (default rtol)", q.K, q.G, q.wall_time_s,
                steps=max(q.extra["steps"].values()), status=q.status)
    return pd.DataFrame(rows)


def jammed(table):
    """Packings that jammed: at most 10 % rattlers (the others are below their jamming
    density: equal disks jam higher, where they partly crystallise)."""
    return (table.rattlers <= 0.1 * table.n) & (table.gamma_contacts > 2)


# ---------------------------------------------------------------------------------------------
# README
# ---------------------------------------------------------------------------------------------

def fmt(x, p=3):
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.{p}g}"


def readme(df, pdt, sa, args: dict) -> str:
    """The README text: the numbers that compare with the paper's statements."""
    lin = df[df.solver == "linear"]
    lmp = df[df.solver == "lammps"]
    ok = lin[lin.status == "ok"]
    tol = 1e-9
    b_k = ((ok.K_ustress <= ok.K * (1 + tol)) & (ok.K <= ok.K_aff * (1 + tol))).mean()
    b_g = ((ok.G_ustress <= ok.G * (1 + tol)) & (ok.G <= ok.G_aff * (1 + tol))).mean()
    f_k = ((ok.K_sig_meas <= ok.K) & (ok.K <= ok.K_eps_meas)).mean()
    f_g = ((ok.G_sig_meas <= ok.G) & (ok.G <= ok.G_eps_meas)).mean()
    over_k = (ok.K_sig_meas > ok.K).mean()
    over_g = (ok.G_sig_meas > ok.G).mean()
    ex = ok[np.isclose(ok["lambda"], 0.5) & (ok.gamma_target >= 4.0)]
    ex = ex.sort_values("gamma_target").head(1)
    lines = ["# Elastic moduli of bonded, non-rotating disk assemblies",
             "",
             "(Rotating disks, the paper's future work: [ROTATING.md](ROTATING.md).)",
             "",
             "Generated by `dem-strain study moduli " + args["cmd"] + "` "
             f"({args['wall']:.0f} s on this machine). Kruyt & Rothenburg (1996), eqs. (31)-(55). "
             "All numbers and figures come from our own assemblies: jammed soft-disk packings "
             f"(N = {args['n']}, radii uniform in [0.8, 1.2] r, packing fraction {PHI}), bonded "
             "to the target gamma by thinning their periodic Delaunay neighbour pairs "
             "(widest gap first, never below 3 bonds per disk for gamma >= 4, 2 below); "
             f"{args['seeds']} packing(s) per point for the linear solve, the first of them "
             "also with LAMMPS. k_n = 1; moduli in units of k_n; G is the pure-shear modulus "
             "(34) (G_35 from (35) is in the CSV).",
             "",
             *([args["note"], ""] if args.get("note") else []),
             "Files: `sweep.csv` (every point, every theory value), `packing_density.csv`, "
             "`speed_accuracy.csv`, figures `fig3`-`fig8`, `fig_failure.png`, "
             "`fig_speed_accuracy.png`.",
             "",
             "## Against the paper's statements",
             ""]
    lines.append(
        f"* **Bounds.** Over the {len(ok)} rigid (status ok) linear points, the discrete "
        "uniform-strain moduli (eq. (27) applied to the actual contacts) are upper bounds and "
        "the discrete uniform-stress moduli (eq. (28)) lower bounds of the exact moduli at "
        f"{100 * b_k:.0f} % (K) and {100 * b_g:.0f} % (G) of the points, as Rothenburg & Kruyt "
        "(1994) prove. The paper's isotropic closed forms with our measured m_s, l0, h0 "
        f"((46),(47) above, (50),(51) below) bracket the linear K at {100 * f_k:.0f} % and "
        f"G at {100 * f_g:.0f} % of the points: they are approximations of the bounds, not "
        "bounds themselves. The uniform-stress closed forms (50), (51) exceed the exact "
        f"moduli at {100 * over_k:.0f} % (K) and {100 * over_g:.0f} % (G) of the rigid points"
        + (f" (e.g. lambda 0.5, gamma {ex.gamma_target.iloc[0]:g}: (50) gives "
           f"{ex.K_sig_meas.iloc[0]:.3f} against the exact {ex.K.iloc[0]:.3f})"
           if len(ex) else "")
        + ". The reason: (50), (51) use h0 = <|h|>, which ignores the tangential part of "
        "each polygon vector h (the discrete compliance weights that part by 1/lambda), "
        "and <|h|>^2 <= <|h|^2>; both make (50), (51) stiffer than the discrete "
        "uniform-stress moduli, which alone are the lower bound. In the figures the closed "
        "forms are labelled 'approximation', the discrete sums 'bound'.")
    geo = lin.drop_duplicates(["seed", "gamma_target"])
    r42 = geo.h0_over_l0 / geo.tan_pi_over_gamma
    hi, lo = geo[geo.gamma_target >= 4.0], geo[geo.gamma_target < 4.0]
    r_hi, r_lo = r42[geo.gamma_target >= 4.0], r42[geo.gamma_target < 4.0]
    text = (f"* **Geometry (39), (42).** Over the {len(hi)} assemblies with gamma >= 4, "
            f"m_s l0 h0 = {hi.ms_l0_h0.min():.3f} to {hi.ms_l0_h0.max():.3f} (eq. (39): about "
            "2; the exact identity (25) holds to round-off on such assemblies, "
            "tests/test_moduli.py) and the measured h0/l0 is "
            f"{r_hi.min():.3f} to {r_hi.max():.3f} times tan(pi/gamma) of eq. (42)")
    if len(lo):
        text += (f"; below gamma = 4 (fewer, larger polygons) m_s l0 h0 rises to "
                 f"{lo.ms_l0_h0.max():.3f}, h0/l0 down to {r_lo.min():.3f} tan(pi/gamma)")
    text += (f". Bond fabric anisotropy 2|phi - I/2| <= {geo.anisotropy.max():.3f}: "
             "isotropic, eq. (36).")
    lines.append(text)
    # heuristic agreement
    def dev(d, col, th):
        return (d[th] / d[col] - 1).abs()
    mid = ok[(ok.gamma_target >= 4.5) & (ok["lambda"] >= 0.25)]
    low = ok[(ok.gamma_target <= 4.25) & (ok.gamma_target >= 4.0)]
    lines.append(
        "* **\"Fairly good\" agreement of (54), (55).** For gamma >= 4.5 and lambda >= 0.25 "
        "the closed forms deviate from the linear solve by at most "
        f"{fmt(dev(mid, 'K', 'K_heu_ideal').max() * 100, 2)} % "
        f"(K) and {fmt(dev(mid, 'G', 'G_heu_ideal').max() * 100, 2)} % (G) "
        f"(median {fmt(dev(mid, 'K', 'K_heu_ideal').median() * 100, 2)} % and "
        f"{fmt(dev(mid, 'G', 'G_heu_ideal').median() * 100, 2)} %); "
        "with the measured geometry, (52), (53): at most "
        f"{fmt(dev(mid, 'K', 'K_heu_meas').max() * 100, 2)} % and "
        f"{fmt(dev(mid, 'G', 'G_heu_meas').max() * 100, 2)} %.")
    rows = []
    for lam in sorted(ok["lambda"].unique()):
        d = low[np.isclose(low["lambda"], lam)]
        if len(d):
            rows.append(f"lambda {lam:g}: K {fmt(dev(d, 'K', 'K_heu_ideal').max() * 100, 2)} %, "
                        f"G {fmt(dev(d, 'G', 'G_heu_ideal').max() * 100, 2)} % (exact K "
                        f"{fmt(d.K.min())}-{fmt(d.K.max())}, G {fmt(d.G.min())}-"
                        f"{fmt(d.G.max())})")
    lines.append(
        "* **Largest deviations at low gamma and low lambda.** For 4 <= gamma <= 4.25 the "
        "largest deviations of (54), (55) from the linear solve are: " + "; ".join(rows) +
        ". The paper attributes this to the system being least stable there; here it is "
        "the rigidity threshold itself (next section): at lambda = 0 the exact moduli fall "
        "to zero at gamma ~ 4 while (54) stays finite (K(4) = k_n/2); (55) does reach 0 "
        "at gamma = 4 for lambda = 0 (G(4) = k_n lambda/(1 + lambda)).")
    neg = lin[lin.G_heu_ideal < 0]
    if len(neg):
        lines.append(
            f"* **Outside 4 <= gamma <= 6** the heuristic (52)-(55) is an extrapolation: "
            f"{len(neg)} rows of sweep.csv (gamma {neg.gamma_target.min():g} to "
            f"{neg.gamma_target.max():g}) have a negative (55), e.g. G(3.2, lambda 0) = "
            f"{theory.heuristic_shear_closed(3.2, KN, 0.0):.3f} k_n; the `theory` solver "
            "reports status `out-of-range` there.")
    # lammps
    both = lin.merge(lmp, on=["seed", "gamma_target", "lambda"], suffixes=("", "_lmp"))
    okb = both[(both.status == "ok") & (both.status_lmp == "ok")]
    if len(okb):
        dk = (okb.K_lmp / okb.K - 1).abs()
        dg = (okb.G_lmp / okb.G - 1).abs()
        within = ((dk <= 0.01) & (dg <= 0.01)).sum()
        lines.append(
            f"* **Two solvers.** LAMMPS ran on the first packing at lambda "
            f"{', '.join(f'{x:g}' for x in sorted(lmp['lambda'].unique()))}. "
            f"On the {len(okb)} points where both are ok, LAMMPS "
            f"(bpm/rotational, rotations frozen; {args.get('lammps_stress', VIRIAL)}) "
            f"and the linear solve agree to "
            f"{fmt(dk.median() * 100, 2)} % / {fmt(dg.median() * 100, 2)} % (median, K / G), "
            f"at worst {fmt(dk.max() * 100, 2)} % / {fmt(dg.max() * 100, 2)} %; "
            f"{within} of {len(okb)} within 1 %.")
        worst = okb.assign(d=np.maximum(dk, dg)).sort_values("d", ascending=False).head(3)
        for _, w in worst.iterrows():
            lines.append(f"  worst: gamma {w.gamma_target:g}, lambda {w['lambda']:g}: "
                         f"K {w.K:.4g} vs {w.K_lmp:.4g}, G {w.G:.4g} vs {w.G_lmp:.4g} "
                         f"(G / affine scale {w.G / w.affine_scale:.3g}, steps "
                         f"{int(max(w.steps_bulk_lmp, w.steps_shear_lmp))})")
        notok = both[(both.status_lmp != "ok") | (both.status != "ok")]
        if len(notok):
            lines.append("  Points where a solver is not ok (linear / LAMMPS): " + ", ".join(
                f"gamma {r.gamma_target:g} lambda {r['lambda']:g}: {r.status} / {r.status_lmp}"
                for _, r in notok.iterrows()) + ".")
    lines += ["", "## Where the methods fail", ""]
    l0 = lin[np.isclose(lin["lambda"], 0.0)]
    if len(l0):
        g = l0.groupby("gamma_target")
        frac = g.apply(lambda d: (d.status == "ok").mean(), include_groups=False)
        first_ok = frac[frac == 1.0].index.min() if (frac == 1.0).any() else np.nan
        lines.append(
            "* lambda = 0: the linear solve reports `mechanism` (a modulus below 1e-8 of the "
            "affine one) for gamma < "
            f"{fmt(first_ok)} (all packings rigid from there up); the floppy-mode count "
            "(nullity of the stiffness matrix minus 2 translations) rises below gamma = 4 "
            "along Maxwell's count 2N - M; "
            "local floppy modes above the threshold leave K, G defined (status ok).")
    for lam in sorted(lin["lambda"].unique()):
        if lam == 0:
            continue
        d = lin[np.isclose(lin["lambda"], lam)]
        lines.append(f"* lambda {lam:g}: status ok at {100 * (d.status == 'ok').mean():.0f} % "
                     f"of the points down to gamma {d.gamma_target.min():g} "
                     f"(floppy modes: max {int(d.floppy_modes.max())}).")
        break
    if len(lmp):
        l0l = lmp[np.isclose(lmp["lambda"], 0.0)]
        if len(l0l):
            lines.append(
                "* LAMMPS damped relaxation at lambda = 0 needs "
                + ", ".join(f"{int(max(r.steps_bulk, r.steps_shear))} steps at gamma "
                            f"{r.gamma_target:g} ({r.status})"
                            for _, r in l0l.sort_values("gamma_target").iterrows())
                + f" (budget {args['lammps_steps']} per load): the relaxation length grows "
                "without bound towards the threshold, where the slowest modes go soft.")
    lines += ["", "## Speed against accuracy", "",
              "Error = max relative error of K and G against the linear solve on the same "
              "network; wall time of one solve of both moduli (theory: including the "
              "tessellation that measures m_s, l0, h0). LAMMPS with a fixed number of "
              "relaxation steps per load, and to its default residual (star in the figure). "
              f"Networks of N = {args.get('n_speed_accuracy', args['n'])} disks "
              "(`speed_accuracy.csv`)."
              + (" " + args["note_speed_accuracy"] if args.get("note_speed_accuracy") else ""),
              ""]
    if sa is not None and len(sa):
        for (gamma, lam), d in sa.groupby(["gamma", "lambda"]):
            parts = [f"{r.method}: {fmt(r.error, 2)} in {fmt(r.wall_time_s, 2)} s"
                     for _, r in d.iterrows()]
            lines.append(f"* gamma {gamma}, lambda {lam}: " + "; ".join(parts) + ".")
    lines += ["", "## Packing density (Fig. 3)", "",
              f"Packings of N = {args.get('n_packing', args['n'])} disks "
              "(`packing_density.csv`). "
              "Eq. (43) is for equal disks that touch (l0 = 2r). The figure therefore shows "
              "equal disks only, with the density measured with the overlaps taken out: "
              "every radius scaled by l0 / <r_p + r_q> over the contacts (the disks of the "
              "compressed packing shrunk until they touch on average), and the contact "
              "number gamma of the compressed packing (rattlers excluded). What it does "
              "not show: the paper's experimental data (Quickenden & Tan 1974) or "
              "polydisperse disks ((43) does not apply to them; listed below for "
              "reference), nor disks that touch exactly (the overlaps are stated).", ""]
    eq = pdt[(pdt.spread == 0.0) & jammed(pdt)]
    if len(eq) and "eta_contact" in eq:
        lines.append("* equal disks, overlaps taken out: " + "; ".join(
            f"gamma {r.gamma_contacts:.2f}: eta {r.eta_contact:.3f} vs (43) {r.eq43:.3f} "
            f"(mean overlap {100 * r.overlap_mean:.2f} %, max {100 * r.overlap_max:.1f} % of "
            f"r_p + r_q; covered fraction with overlaps {r.packing_density:.3f})"
            for _, r in eq.iterrows()) + ".")
        dev = eq.eta_contact - eq.eq43
        lines.append(f"* eta - (43) for equal disks: {dev.min():+.3f} to {dev.max():+.3f} "
                     "(with the overlaps counted as covered area: "
                     f"{(eq.packing_density - eq.eq43).min():+.3f} to "
                     f"{(eq.packing_density - eq.eq43).max():+.3f}).")
    d = pdt[(pdt.spread == 0.2) & jammed(pdt)]
    if len(d):
        lines.append("* not the premise of (43), for reference: radius spread 0.2 "
                     "(covered fraction): " + "; ".join(
                         f"gamma {r.gamma_contacts:.2f}: eta {r.packing_density:.3f}"
                         for _, r in d.iterrows()) + ".")
    lines += ["", "## Notes on the methods", "",
              "* Linear solve: sparse stiffness matrix of the fluctuations, SuperLU of "
              "A + 1e-12 mean(diag) I with iterative refinement (handles the translations and "
              "floppy modes), moduli from the package's stress (8) and strain (19); floppy "
              "modes from the dense eigenvalues of A (zero below 1e-10 of the largest).",
              "* LAMMPS: `lammps_inputs/moduli.in`, bond_style bpm/rotational (Kr = k_n, "
              "Ks = k_t), rotations frozen, strain by change_box remap, fix viscous "
              "relaxation to max |F| < rtol k_n e l0; "
              + ("the stress is LAMMPS's own bond "
                 "virial (compute pressure NULL virial, sigma = -P: bpm/rotational tallies "
                 "its full bond force, tested bond by bond against its formula), the strain "
                 "(19) from the written positions, each load at +e and -e (central "
                 "differences: the O(e) nonlinearity cancels)"
                 if args.get("lammps_stress", VIRIAL) == VIRIAL else
                 "in these runs: " + args["lammps_stress"]) + ". Its shear angle is acos of a dot product, "
              "resolved to ~1.5e-8 rad: hence e = 1e-3 for lambda > 0 and e = 1e-6, "
              "rtol = 1e-6 for lambda = 0, where non-affine motion near the threshold makes "
              "the nonlinearity large.",
              "* With the idealised geometry (39), (42) the uniform-strain and uniform-stress "
              "bulk moduli coincide, k_n / (2 tan(pi/gamma)); (54), (55) instead take the "
              "uniform-strain values at gamma = 6 and the uniform-stress values at gamma = 4, "
              "as the paper does.",
              ""]
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# driver
# ---------------------------------------------------------------------------------------------

def draw(outdir: Path, df, pdt, sa, meta: dict, figures=None) -> None:
    """The README from the tables (also used by ``--replot``), and the figures when given a
    drawing function ``figures(outdir, df, pdt, sa, meta)`` (the CLI passes
    :func:`dem_strain.plots.moduli.draw_moduli_figures`: this layer draws nothing itself)."""
    if figures is not None:
        figures(outdir, df, pdt, sa, meta)
    atomic_write_text(outdir / "README.md", readme(df, pdt, sa, meta))


def replot(out: str = "docs/moduli", quiet: bool = False, figures=None) -> int:
    """Redraw figures and README from the CSV files a previous study wrote under ``out``."""
    import json

    import pandas as pd
    from ..errors import InputError
    outdir = Path(out)
    need = ["sweep.csv", "packing_density.csv", "speed_accuracy.csv", "study.json"]
    missing = [f for f in need if not (outdir / f).is_file()]
    if missing:
        raise InputError(f"no previous study under {outdir} (missing {', '.join(missing)})")
    df = pd.read_csv(outdir / "sweep.csv")
    pdt = pd.read_csv(outdir / "packing_density.csv")
    sa = pd.read_csv(outdir / "speed_accuracy.csv")
    meta = json.loads((outdir / "study.json").read_text())
    draw(outdir, df, pdt, sa, meta, figures)
    say(quiet, f"redrew {outdir}/")
    return 0


def check_sweep(particles: int, seeds: int, gammas, lambdas) -> None:
    """The sweep's arguments (both studies), or InputError naming the first bad one."""
    from ..errors import InputError
    if particles < 50:
        raise InputError(f"--particles must be at least 50 (got {particles})")
    if seeds < 1:
        raise InputError(f"--seeds must be at least 1 (got {seeds})")
    bad = [g for g in gammas if not (2.0 < g <= 6.0)]
    if bad:
        raise InputError(f"gammas must be in (2, 6] (got {bad[0]:g})")
    bad = [x for x in lambdas if not (0.0 <= x)]
    if bad:
        raise InputError(f"lambdas must be >= 0 (got {bad[0]:g})")


def run_study(gammas=None, lambdas=None, particles: int = 400, seeds: int = 2,
              lammps_lambdas=None, lammps_steps: int = 40000, use_lammps: bool = True,
              out: str = "docs/moduli", quiet: bool = False, figures=None,
              packing_particles: int | None = None) -> int:
    """Run the sweep and write CSV, README and (with ``figures``, see :func:`draw`) figures
    under ``out``. Returns 0."""
    import tempfile
    from ..errors import InputError
    gammas = tuple(DEFAULT_GAMMAS if gammas is None else gammas)
    lambdas = tuple(DEFAULT_LAMBDAS if lambdas is None else lambdas)
    lammps_lambdas = tuple(DEFAULT_LAMMPS_LAMBDAS if lammps_lambdas is None else lammps_lambdas)
    packing_particles = particles if packing_particles is None else packing_particles
    if packing_particles < 50:
        raise InputError(f"--packing-particles must be at least 50 (got {packing_particles})")
    check_sweep(particles, seeds, gammas, lambdas + lammps_lambdas)
    outdir = Path(out)
    outdir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="dem_strain_study_") as tmp:
        work = Path(tmp)
        pdt = packing_density_table(packing_particles, quiet)
        write_csv(outdir / "packing_density.csv", pdt)
        df = sweep(particles, gammas, lambdas, seeds, lammps_lambdas, lammps_steps,
                   use_lammps, work, quiet)
        write_csv(outdir / "sweep.csv", df)
        sa = speed_accuracy(particles, work, quiet, use_lammps=use_lammps)
        write_csv(outdir / "speed_accuracy.csv", sa)
    cmd = (sweep_args(particles, seeds, gammas, lambdas, lammps_lambdas)
           + f" --lammps-steps {lammps_steps}"
           + ("" if packing_particles == particles
              else f" --packing-particles {packing_particles}")
           + ("" if use_lammps else " --no-lammps"))
    meta = {"cmd": cmd, "wall": time.perf_counter() - t0, "n": particles, "seeds": seeds,
            "n_packing": packing_particles,
            "lammps_steps": lammps_steps, "lambdas": list(lambdas)}
    from ..reports import atomic_write_json
    atomic_write_json(outdir / "study.json", meta)
    draw(outdir, df, pdt, sa, meta, figures)
    say(quiet, f"wrote {outdir}/ ({time.perf_counter() - t0:.0f} s)")
    return 0


__all__ = ["DEFAULT_GAMMAS", "DEFAULT_LAMBDAS", "DEFAULT_LAMMPS_LAMBDAS", "PACKING_PHIS", "PHI",
           "KN", "check_sweep", "say", "fmt", "write_csv", "sweep_networks", "sweep_args",
           "theory_columns", "jammed", "packing_density_table", "sweep", "speed_accuracy",
           "readme", "draw", "replot", "run_study"]
