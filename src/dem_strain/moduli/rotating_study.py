"""``dem-strain study moduli-rotating``: the paper's closing "future work", bonded disks that
rotate, measured on the same assemblies as the non-rotating study.

Everything is computed here (figures are drawn by :mod:`dem_strain.plots.moduli_rotating`):

* ``rotating_sweep.csv``: one row per (packing seed, gamma, lambda, model) with K, G (34),
  G_35 (35), status and floppy modes, for the models
  ``fixed`` (non-rotating disks, eqs. (31), (32): the paper's case), ``rotating`` (three
  degrees of freedom per disk, bond acting at the radius-proportional point; the law of
  :mod:`.linear`), and on the first packing ``lammps`` (bond_style bpm/rotational with the
  rotations integrated, whose law is the midpoint one) next to ``rotating_midpoint`` (the
  exact linear solve of that same law: like with like). Theory columns on every row: the
  uniform-strain moduli (46), (47) with the measured geometry, their discrete form
  (upper bound for both kinds of disk), the uniform strain of the centres with the
  rotations relaxed (upper bound of the rotating moduli, derived in :mod:`.linear`), the
  uniform-stress (50), (51) and the heuristic (52), (53) of the non-rotating theory;
* ``ROTATING.md``: the numbers, each labelled measured or theory.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..reports import atomic_write_json, atomic_write_text
from .linear import BondNetwork, relaxed_rotation_moduli, solve_linear
# the same assemblies, theory values and helpers as the non-rotating study
from .study import (KN, PHI, check_sweep, fmt, say, sweep_args, sweep_networks,
                    theory_columns, write_csv)

DEFAULT_GAMMAS = (3.0, 3.1, 3.25, 3.5, 3.75, 4.0, 4.25, 4.5, 4.75, 5.0, 5.12, 5.5, 6.0)
DEFAULT_LAMBDAS = (0.0, 0.05, 0.1, 0.25, 0.5, 0.75, 1.0)
DEFAULT_LAMMPS_LAMBDAS = (0.1, 0.5, 1.0)
DEFAULT_LAMMPS_GAMMAS = (3.25, 3.75, 4.25, 5.0, 6.0)


# the non-rotating study's theory columns that this study keeps (CSV order)
THEORY_COLUMNS = ("K_eps_meas", "G_eps_meas", "K_sig_meas", "G_sig_meas", "K_heu_ideal",
                  "G_heu_ideal", "K_aff", "G_aff")


def _theory(bn: BondNetwork, lam: float) -> dict:
    cols = theory_columns(bn, lam)
    rel = relaxed_rotation_moduli(bn, KN, lam * KN)
    return {**{k: cols[k] for k in THEORY_COLUMNS},
            "K_relaxed_rot": rel["K"], "G_relaxed_rot": rel["G"],
            "affine_scale": cols["affine_scale"]}


def rotating_sweep(n: int, gammas, lambdas, seeds: int, lammps_lambdas, lammps_gammas,
                   lammps_steps: int, use_lammps: bool, workdir: Path | None,
                   quiet: bool = False, lammps_rtol: float | None = None):
    """The gamma x lambda sweep with and without rotations (module docstring)."""
    import pandas as pd
    rows = []
    for seed, _, gamma, a, snap, bn in sweep_networks(n, gammas, seeds):
        base = {"seed": seed, "gamma_target": gamma, "gamma": bn.network.coordination,
                "n_particles": a.n_particles, "n_network": len(bn.rows),
                "n_bonds_network": len(bn.l)}
        for lam in lambdas:
            th = _theory(bn, lam)
            runs = [("fixed", dict()), ("rotating", dict(rotations=True))]
            lmp_here = (use_lammps and seed == 0
                        and any(np.isclose(lam, x) for x in lammps_lambdas)
                        and any(np.isclose(gamma, x) for x in lammps_gammas))
            if lmp_here:
                runs.append(("rotating_midpoint",
                             dict(rotations=True, contact_point="midpoint")))
            for model, kw in runs:
                r = solve_linear(snap, KN, lam * KN, network=bn, **kw)
                rows.append({**base, "lambda": lam, "model": model, "solver": "linear",
                             "K": r.K, "G": r.G, "G_35": r.G_35, "status": r.status,
                             "floppy_modes": r.floppy_modes, "steps": np.nan,
                             "wall_time_s": r.wall_time_s, **th})
                say(quiet, f"seed {seed} gamma {gamma:5.2f} lambda {lam:4.2f} {model}: "
                           f"K {r.K:.5g} G {r.G:.5g} {r.status} floppy "
                           f"{r.floppy_modes} ({r.wall_time_s:.2f} s)")
            if lmp_here:
                from .lammps_solver import solve_lammps
                q = solve_lammps(snap, KN, lam * KN, steps=lammps_steps, workdir=workdir,
                                 count_floppy=False, rotations=True, rtol=lammps_rtol)
                rows.append({**base, "lambda": lam, "model": "lammps", "solver": "lammps",
                             "K": q.K, "G": q.G, "G_35": np.nan, "status": q.status,
                             "floppy_modes": np.nan,
                             "steps": max(q.extra["steps"].values()),
                             "wall_time_s": q.wall_time_s, **th})
                say(quiet, f"    lammps (rotating): K {q.K:.5g} G {q.G:.5g} {q.status} "
                           f"steps {q.extra['steps']} ({q.wall_time_s:.1f} s)")
    return pd.DataFrame(rows)


def readme(df, meta: dict) -> str:
    """The README text of the rotating study: measured numbers, then theory, labelled."""
    fixed = df[df.model == "fixed"].set_index(["seed", "gamma_target", "lambda"])
    rot = df[df.model == "rotating"].set_index(["seed", "gamma_target", "lambda"])
    both = fixed.join(rot[["K", "G", "status", "floppy_modes"]].add_suffix("_rot"))
    ok = both[(both.status == "ok") & (both.status_rot == "ok")]
    pos = ok[ok.index.get_level_values("lambda") > 0]
    lines = ["# Bonded disks that rotate (the paper's future work)", "",
             f"Generated by `dem-strain study moduli-rotating {meta['cmd']}` "
             f"({meta['wall']:.0f} s on this machine). Assemblies built as in the "
             f"non-rotating study in this folder, here of N = {meta['n']} disks (jammed "
             "packings, radii uniform "
             f"in [0.8, 1.2] r, packing fraction {PHI}, thinned to gamma), "
             f"{meta['seeds']} packing(s) per point; k_n = 1, moduli in units of k_n, G the "
             "pure-shear modulus (34).", "",
             "Contact law with rotations (three degrees of freedom per disk): each bond acts "
             "at the point that divides the branch vector in proportion to the radii, "
             "a_p = |l| r_p/(r_p + r_q); with n = l/|l|, t = (-n_y, n_x), du = u_q - u_p: "
             "dn = n.du, dt = t.du - (a_p w_p + a_q w_q), f_n = k_n dn, f_t = k_t dt, as in "
             "(31), (32). Non-rotating disks (the paper) have w = 0.", "",
             "Files: `rotating_sweep.csv` (every point and model, every theory value), "
             "figures `figR1`-`figR5`.", "",
             "## Measured (exact linear solves and LAMMPS)", ""]
    if len(pos):
        rg = pos.G_rot / pos.G
        rk = pos.K_rot / pos.K
        lines.append(
            f"* **Rotations lower the moduli.** Over the {len(pos)} points with lambda > 0 "
            "where both are rigid, G(rotating) < G(non-rotating) at "
            f"{100 * (pos.G_rot < pos.G).mean():.0f} % of them (ratio "
            f"{fmt(rg.min())} to {fmt(rg.max())}, median {fmt(rg.median())}) and "
            f"K(rotating) <= K(non-rotating) at {100 * (pos.K_rot <= pos.K * (1 + 1e-12)).mean():.0f} % "
            f"(ratio {fmt(rk.min())} to {fmt(rk.max())}). More freedom, less stored "
            "energy for the same strain: the rotating moduli can only be lower.")
        per = []
        for gamma in sorted(pos.index.get_level_values("gamma_target").unique()):
            d = pos.xs(gamma, level="gamma_target")
            d5 = d[np.isclose(d.index.get_level_values("lambda"), 0.5)]
            if len(d5):
                per.append(f"gamma {gamma:g}: {fmt((d5.G_rot / d5.G).mean())}")
        if per:
            lines.append("* G(rotating)/G(non-rotating) at lambda 0.5 by gamma: "
                         + "; ".join(per) + ". The loss grows as gamma falls towards 3.")
    l0 = both[np.isclose(both.index.get_level_values("lambda"), 0.0)]
    if len(l0):
        okl0 = l0[(l0.status == "ok") & (l0.status_rot == "ok")]
        if len(okl0):
            d = (okl0.G_rot / okl0.G - 1).abs().max()
            lines.append(f"* lambda = 0: no tangential force, so rotations change nothing "
                         f"(largest relative difference of G {fmt(d, 2)}); each rotation "
                         "is then a floppy mode of its own.")
    # rigidity threshold
    thr = []
    for lam in sorted(df["lambda"].unique()):
        for model in ("fixed", "rotating"):
            d = df[(df.model == model) & np.isclose(df["lambda"], lam)]
            g = d.groupby("gamma_target").status.apply(lambda s: (s == "ok").all())
            first = g[g].index.min() if g.any() else np.nan
            below = g[~g].index.max() if (~g).any() else np.nan
            thr.append((lam, model, first, below))
    rows = []
    for lam in sorted(df["lambda"].unique()):
        f = [t for t in thr if t[0] == lam]
        rows.append(f"lambda {lam:g}: non-rotating rigid from gamma "
                    f"{fmt(f[0][2])}" + (f" (mechanism at {fmt(f[0][3])})"
                                          if np.isfinite(f[0][3]) else "")
                    + f", rotating rigid from {fmt(f[1][2])}"
                    + (f" (mechanism at {fmt(f[1][3])})" if np.isfinite(f[1][3]) else ""))
    lines.append("* **Rigidity threshold** (status over every packing at the target gamma; "
                 "the sweep's lowest gamma is "
                 f"{fmt(min(df.gamma_target))}): " + "; ".join(rows) + ".")
    lmp = df[df.model == "lammps"].set_index(["seed", "gamma_target", "lambda"])
    mid = df[df.model == "rotating_midpoint"].set_index(["seed", "gamma_target", "lambda"])
    if len(lmp):
        j = lmp.join(mid[["K", "G", "status"]].add_suffix("_mid")).join(
            rot[["K", "G"]].add_suffix("_rad"))
        jo = j[(j.status == "ok") & (j.status_mid == "ok")]
        if len(jo):
            dk = (jo.K / jo.K_mid - 1).abs()
            dg = (jo.G / jo.G_mid - 1).abs()
            rk = (jo.K / jo.K_rad - 1).abs()
            rg = (jo.G / jo.G_rad - 1).abs()
            lines.append(
                f"* **LAMMPS with rotations integrated** (bpm/rotational, nve/bpm/sphere, "
                f"{len(jo)} of {len(j)} points ok): against the exact solve of its own law "
                f"(bond at the midpoint) it agrees to {fmt(dk.max() * 100, 2)} % (K) and "
                f"{fmt(dg.max() * 100, 2)} % (G) at worst (median "
                f"{fmt(dk.median() * 100, 2)} %, {fmt(dg.median() * 100, 2)} %); against "
                f"the radius-proportional law at worst {fmt(rk.max() * 100, 2)} % (K), "
                f"{fmt(rg.max() * 100, 2)} % (G): the contact-point difference, for radii "
                "within 20 % of the mean.")
            bad = j[j.status != "ok"]
            if len(bad):
                lines.append("  LAMMPS not ok: " + ", ".join(
                    f"gamma {i[1]:g} lambda {i[2]:g}: {r.status} ({int(r.steps)} steps)"
                    for i, r in bad.iterrows()) + ".")
    lines += ["", "## Theory (labelled as such in the figures)", ""]
    if len(pos):
        ub_aff = (pos.G_rot <= pos.G_aff * (1 + 1e-9)).mean()
        ub_rel = (pos.G_rot <= pos.G_relaxed_rot * (1 + 1e-9)).mean()
        lb_sig = (pos.G_rot >= pos.G_sig_meas).mean()
        heu = (pos.G_heu_ideal / pos.G_rot - 1).abs()
        mid_range = pos[(pos.index.get_level_values("gamma_target") >= 4.5)]
        lines.append(
            "* **Upper bounds.** Uniform strain with w = 0, discrete (27) on the actual "
            "contacts, is kinematically admissible for rotating disks too: above the "
            f"rotating G at {100 * ub_aff:.0f} % of the points. Uniform strain of the "
            "centres with the rotations relaxed (each w chosen to minimise the energy; "
            "derived here, `relaxed_rotation_moduli`) is the tighter upper bound: at "
            f"{100 * ub_rel:.0f} %.")
        lines.append(
            "* **No uniform-stress lower bound.** f = sigma h (28) balances the forces on "
            "every disk but not the torques (sum a_p f_t is not zero), so it is not "
            "statically admissible for rotating disks: (50), (51) and their discrete form "
            "bound nothing here. The measured rotating G lies above (51) with the measured "
            f"geometry at {100 * lb_sig:.0f} % of the points only.")
        if len(mid_range):
            h = (mid_range.G_heu_ideal / mid_range.G_rot - 1).abs()
            lines.append(
                "* **The non-rotating heuristic (55)** over-predicts the rotating G: for "
                f"gamma >= 4.5 it deviates by {fmt(h.median() * 100, 2)} % (median), "
                f"{fmt(h.max() * 100, 2)} % at worst (over all points with lambda > 0: "
                f"median {fmt(heu.median() * 100, 2)} %).")
    lines.append(
        "* **Maxwell counting with rotations.** Three degrees of freedom per disk, two "
        "constraints per bond (k_t > 0): isostatic at gamma = 3, against gamma = 2 for "
        "non-rotating disks with k_t > 0 and gamma = 4 with k_t = 0. Floppy modes per disk "
        ">= 3 - gamma (k_t > 0); with k_t = 0 every rotation is free, so 1 + the "
        "non-rotating count, >= 1 + max(0, 2 - gamma/2). The figure compares the counted nullity (dense eigenvalues of the 3N x 3N stiffness "
        "matrix) with these lines.")
    lines.append(
        "* Published rotating-particle theory: the paper gives none (it names rotating "
        "bonded disks as future work). The bounds above are derived here from the law as "
        "stated; the honeycomb lattice is a case where rotations change nothing (the "
        "uniform-stress field is torque-balanced there: G = (51) exactly, "
        "tests/test_moduli_rotating.py).")
    lines += ["", "## Notes on the methods", "",
              "* Exact linear solve: sparse 3N x 3N stiffness C^T diag(k_n, k_t) C, SuperLU "
              "with iterative refinement, moduli from the package's stress (8) and strain "
              "(19); tested to 1e-9 against a dense solve written from the law as stated.",
              "* LAMMPS: `lammps_inputs/moduli.in -var rotate 1`: fix nve/bpm/sphere disc, "
              "fix viscous + viscous/sphere, relaxation to max(|F|, |torque|/r) < rtol k_n "
              "e l0 plus, on each disk, the slack of its bonds' angle resolution: "
              "bpm/rotational's shear angle and relative rotation are acos of a cosine, "
              "resolved to ~6e-8 rad near zero, and a bond whose angle ends there leaves its "
              "disks a residual ~1e-8 k_t |l| that no relaxation removes (measured: "
              "without this allowance 2 of 15 400-disk networks at lambda 1, gamma 3.75 "
              "and 5, never met the strict criterion in 150000 steps; on two disks and on a "
              "triangular lattice, tests/test_moduli_lammps.py, "
              "tests/test_moduli_rotating_lammps.py); the stress is LAMMPS's own bond "
              "virial, central differences at +-e. "
              "Its law, measured on two disks (tests/test_moduli_rotating_lammps.py), puts "
              "the contact point at the bond midpoint whatever the radii; no Kr, Ks, Kt, Kb "
              "moves it (the radius-proportional law's energy has a cross term between the "
              "midpoint shear and w_p - w_q that the bending spring Kb cannot make).",
              "* The LAMMPS residual criterion limits the agreement where the network is "
              "soft: near gamma = 3 (isostatic for rotating disks) a residual force moves "
              "the soft modes far. Measured on the sweep's gamma 3.25, lambda 0.1 network "
              "(400 disks, G 0.10 of the affine modulus): 1.3 % off in G at rtol 1e-4 of "
              "k_n e l0, 1.3e-4 at rtol 1e-6 (3-4 times the steps); on 100 disks, 7 % at "
              "gamma 3.25 and 40 % at gamma 3.1 at rtol 1e-4, 0.09 % and 0.8 % at 1e-6 "
              "(tests/test_moduli_rotating_lammps.py). The solver's default with rotations "
              "is therefore rtol 1e-6; these runs used rtol "
              f"{meta.get('lammps_rtol', 1e-4):g} (`--lammps-rtol`; CLI `moduli --rtol`)"
              + (", the default when they ran, which limits the LAMMPS agreement above "
                 "near gamma = 3" if meta.get("lammps_rtol", 1e-4) > 1e-6 else "")
              + ".", ""]
    return "\n".join(lines)


def run_rotating_study(gammas=None, lambdas=None, particles: int = 400, seeds: int = 1,
                       lammps_lambdas=None, lammps_gammas=None, lammps_steps: int = 40000,
                       use_lammps: bool = True, out: str = "docs/moduli",
                       quiet: bool = False, replot: bool = False,
                       lammps_rtol: float | None = None):
    """Run (or, with ``replot``, reload from the CSV) the rotating study under ``out``:
    writes ``rotating_sweep.csv``, ``rotating_study.json`` and ``ROTATING.md``; returns the
    table (the figures are drawn by :func:`dem_strain.plots.moduli_rotating.draw_rotating`,
    called by the CLI)."""
    import json
    import tempfile

    import pandas as pd
    from ..errors import InputError
    outdir = Path(out)
    csv = outdir / "rotating_sweep.csv"
    meta_path = outdir / "rotating_study.json"
    if replot:
        if not (csv.is_file() and meta_path.is_file()):
            raise InputError(f"no previous rotating study under {outdir}")
        df = pd.read_csv(csv)
        meta = json.loads(meta_path.read_text())
    else:
        gammas = tuple(DEFAULT_GAMMAS if gammas is None else gammas)
        lambdas = tuple(DEFAULT_LAMBDAS if lambdas is None else lambdas)
        lammps_lambdas = tuple(DEFAULT_LAMMPS_LAMBDAS if lammps_lambdas is None
                               else lammps_lambdas)
        lammps_gammas = tuple(DEFAULT_LAMMPS_GAMMAS if lammps_gammas is None
                              else lammps_gammas)
        check_sweep(particles, seeds, gammas, lambdas + lammps_lambdas)
        if lammps_rtol is None:         # the solver's default with rotations
            from .lammps_solver import default_load
            lammps_rtol = default_load(KN, KN, None, None, rotations=True)[1]
        if not lammps_rtol > 0:
            raise InputError(f"--lammps-rtol must be positive (got {lammps_rtol:g})")
        outdir.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        with tempfile.TemporaryDirectory(prefix="dem_strain_rot_") as tmp:
            df = rotating_sweep(particles, gammas, lambdas, seeds, lammps_lambdas,
                                lammps_gammas, lammps_steps, use_lammps, Path(tmp), quiet,
                                lammps_rtol)
        write_csv(csv, df)
        cmd = (sweep_args(particles, seeds, gammas, lambdas, lammps_lambdas)
               + f" --lammps-gammas {' '.join(map(str, lammps_gammas))} "
               f"--lammps-steps {lammps_steps} "
               f"--lammps-rtol {lammps_rtol:g}"
               + ("" if use_lammps else " --no-lammps"))
        meta = {"cmd": cmd, "wall": time.perf_counter() - t0, "n": particles,
                "seeds": seeds, "lammps_rtol": lammps_rtol}
        atomic_write_json(meta_path, meta)
    atomic_write_text(outdir / "ROTATING.md", readme(df, meta))
    return df


__all__ = ["DEFAULT_GAMMAS", "DEFAULT_LAMBDAS", "DEFAULT_LAMMPS_LAMBDAS", "DEFAULT_LAMMPS_GAMMAS",

           "rotating_sweep", "readme", "run_rotating_study"]
