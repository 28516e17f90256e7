"""Figures of ``dem-strain study moduli`` (the paper's Figs. 3-8, failure map, speed vs
accuracy), drawn from the tables :mod:`dem_strain.moduli.study` computes."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ..moduli import theory  # noqa: E402
from ..moduli.study import KN, jammed  # noqa: E402


def _sample(meta: dict) -> str:
    """The sample behind a figure, for its title: disks per assembly and packings."""
    return f"N = {meta['n']} disks, {meta['seeds']} packing(s), LAMMPS on the first"


def _mean_by_gamma(df, col):
    g = df.groupby("gamma_target")
    return g["gamma"].mean().values, g[col].mean().values, g[col].std().fillna(0).values


def fig3(pd_table, out: Path, n: int | None = None):
    """Eq. (43) against equal disks, density with the overlaps taken out (the premise of
    (43): equal disks that touch); the covered fraction with overlaps as open markers."""
    fig, ax = plt.subplots(figsize=(6, 4.4))
    gg = np.linspace(3.5, 6.2, 100)
    ax.plot(gg, [theory.packing_density(g) for g in gg], "k-",
            label="theory: eq. (43), equal disks in contact")
    ax.axhline(np.pi / (2 * np.sqrt(3)), color="k", lw=0.5, ls=":")
    d = pd_table[(pd_table.spread == 0.0) & jammed(pd_table)]
    if "eta_contact" in d:
        ax.plot(d.gamma_contacts, d.eta_contact, "s", color="C0",
                label="measured: equal disks, overlaps taken out\n(radii scaled to the mean "
                      "contact distance)")
    ax.plot(d.gamma_contacts, d.packing_density, "s", mfc="none", color="C7",
            label="measured: equal disks, covered fraction\nwith overlaps (not the premise "
                  "of (43))")
    for _, r in d.iterrows():
        if "overlap_mean" in d:
            ax.annotate(f"{100 * r.overlap_mean:.1f} %", (r.gamma_contacts, r.eta_contact),
                        fontsize=6, xytext=(4, -8), textcoords="offset points")
    ax.text(3.55, np.pi / (2 * np.sqrt(3)) + 0.003, "pi/(2 sqrt 3), hexagonal", fontsize=7)
    ax.set_xlabel("coordination number gamma (contacts of the compressed packing, rattlers\n"
                  "excluded; packings with > 10 % rattlers did not jam and are left out)")
    ax.set_ylabel("packing density eta")
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title("Fig. 3: equal disks vs (43) (labels: mean overlap / (r_p + r_q))"
                 + (f"\nN = {n} disks per packing" if n else ""), fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "fig3_packing_density.png", dpi=120)
    plt.close(fig)


def _bounds_figure(df, lam, col, out, name, title):
    lin = df[(df.solver == "linear") & np.isclose(df["lambda"], lam)]
    lmp = df[(df.solver == "lammps") & np.isclose(df["lambda"], lam)]
    fig, ax = plt.subplots(figsize=(6, 4.3))
    x, y, s = _mean_by_gamma(lin, col)
    ax.errorbar(x, y, yerr=s, fmt="o", color="C0",
                label="measured: exact linear solve (mean, std over packings)")
    if len(lmp):
        ok = lmp.status == "ok"
        ax.plot(lmp.gamma[ok], lmp[col][ok], "x", color="C3", ms=8,
                label="measured: LAMMPS (ok)")
        if (~ok).any():
            ax.plot(lmp.gamma[~ok], lmp[col][~ok], "+", color="C7", ms=8,
                    label="LAMMPS (not-converged / mechanism)")
    # only (46) / (50) apply to K, (47) / (51) to G; with the idealised geometry (39), (42)
    # the two K curves are one and the same, k_n / (2 tan(pi / gamma))
    eq_eps, eq_sig = ("(46)", "(50)") if col == "K" else ("(47)", "(51)")
    curves = [(f"{col}_eps_meas", f"theory: uniform strain {eq_eps}, measured geometry "
               "(approximation, not a bound)", "C1-"),
              (f"{col}_sig_meas", f"theory: uniform stress {eq_sig}, measured geometry "
               "(approximation, not a bound)", "C2-"),
              (f"{col}_aff", "theory: uniform strain on the actual contacts (upper bound)",
               "C1:"),
              (f"{col}_ustress", "theory: uniform stress on the actual contacts (lower "
               "bound)", "C2:")]
    if col == "K":
        curves.insert(1, (f"{col}_eps_ideal", f"theory: {eq_eps} = {eq_sig} idealised (39), "
                          "(42): one curve, k_n/(2 tan(pi/gamma))", "C5--"))
    else:
        curves.insert(1, (f"{col}_eps_ideal", f"theory: {eq_eps}, idealised (39), (42)",
                          "C1--"))
        curves.insert(3, (f"{col}_sig_ideal", f"theory: {eq_sig}, idealised (39), (42)",
                          "C2--"))
    for c, lab, sty in curves:
        x, y, _ = _mean_by_gamma(lin, c)
        ax.plot(x, y, sty, label=lab, lw=1.2)
    ax.set_xlabel("coordination number gamma")
    ax.set_ylabel(f"{col} / k_n")
    ax.set_title(title, fontsize=9)
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(out / name, dpi=120)
    plt.close(fig)


def fig6(df, out: Path, gamma=5.12, sample: str = ""):
    lin = df[(df.solver == "linear") & np.isclose(df.gamma_target, gamma)]
    lmp = df[(df.solver == "lammps") & np.isclose(df.gamma_target, gamma)]
    if not len(lin):
        return
    fig, ax = plt.subplots(figsize=(6, 4.3))
    g = lin.groupby("lambda")
    lam = np.array(sorted(lin["lambda"].unique()))
    ax.errorbar(lam, g.G.mean().values, yerr=g.G.std().fillna(0).values, fmt="o",
                label="measured: exact linear solve")
    if len(lmp):
        ax.plot(lmp["lambda"], lmp.G, "x", color="C3", ms=8, label="measured: LAMMPS")
    for c, lab, sty in (("G_eps_meas", "theory: uniform strain (47), measured geometry "
                         "(approximation)", "C1-"),
                        ("G_sig_meas", "theory: uniform stress (51), measured geometry "
                         "(approximation, not a bound)", "C2-"),
                        ("G_aff", "theory: uniform strain on the contacts (upper bound)", "C1:"),
                        ("G_ustress", "theory: uniform stress on the contacts (lower bound)",
                         "C2:"),
                        ("G_heu_meas", "theory: heuristic (53), measured geometry", "C4-"),
                        ("G_heu_ideal", "theory: heuristic (55)", "C4--")):
        ax.plot(lam, g[c].mean().values, sty, label=lab)
    ax.set_xlabel("lambda = k_t / k_n")
    ax.set_ylabel("G / k_n")
    ax.set_title(f"Fig. 6: shear modulus vs lambda, gamma = {gamma}"
                 + (f"\n{sample}" if sample else ""), fontsize=9)
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(out / "fig6_shear_vs_lambda.png", dpi=120)
    plt.close(fig)


def fig78(df, out: Path, col: str, name: str, title: str, lambdas=(0.0, 0.1, 0.25, 0.5, 1.0)):
    fig, ax = plt.subplots(figsize=(6.2, 5.4))
    gg = np.linspace(4.0, 6.0, 50)
    for k, lam in enumerate(lambdas):
        lin = df[(df.solver == "linear") & np.isclose(df["lambda"], lam)]
        if not len(lin):
            continue
        c = f"C{k}"
        ok = lin[lin.status == "ok"]
        mech = lin[lin.status != "ok"]
        x, y, s = _mean_by_gamma(ok, col) if len(ok) else ([], [], [])
        ax.errorbar(x, y, yerr=s, fmt="o", color=c, ms=4,
                    label=f"measured (linear), lambda {lam:g}")
        if len(mech):
            ax.plot(mech.gamma, mech[col], "o", mfc="none", color=c, ms=4)
        lmp = df[(df.solver == "lammps") & np.isclose(df["lambda"], lam)]
        if len(lmp):
            ax.plot(lmp.gamma, lmp[col], "x", color=c, ms=7)
        if col == "G":
            th = [theory.heuristic_shear_closed(g, KN, lam * KN) for g in gg]
            ax.plot(gg, th, "-", color=c, lw=1)
    if col == "K":   # (54) does not depend on lambda
        ax.plot(gg, [theory.heuristic_bulk_closed(g, KN) for g in gg], "k-", lw=1.2,
                label="theory: eq. (54), any lambda (holds for 4 <= gamma <= 6)")
    else:
        ax.plot([], [], "k-", label="theory: eq. (55), colour = lambda (4 <= gamma <= 6)")
    ax.plot([], [], "kx", label="measured: LAMMPS")
    ax.plot([], [], "ko", mfc="none", label="measured: linear, mechanism")
    ax.set_xlabel("coordination number gamma")
    ax.set_ylabel(f"{col} / k_n")
    ax.set_title(title, fontsize=9)
    ax.set_ylim(bottom=0)
    # below the axes: inside, it covered the lambda = 1 points (7 entries, curves everywhere)
    ax.legend(fontsize=7, ncol=2, loc="upper center", bbox_to_anchor=(0.5, -0.13))
    fig.tight_layout()
    fig.savefig(out / name, dpi=120)
    plt.close(fig)


def fig_failure(df, out: Path, sample: str = ""):
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.3))
    lams = sorted(df["lambda"].unique())
    for k, lam in enumerate(lams):
        c = f"C{k}"
        lin = df[(df.solver == "linear") & np.isclose(df["lambda"], lam)]
        g = lin.groupby("gamma_target")
        x = g.gamma.mean().values
        rel = (lin.G / lin.affine_scale).clip(lower=1e-17)
        lin = lin.assign(relG=rel)
        y = lin.groupby("gamma_target").relG.median().values
        axes[0].semilogy(x, y, "o-", color=c, ms=4, label=f"lambda {lam:g}")
        mech = lin[lin.status == "mechanism"]
        axes[0].semilogy(mech.gamma, mech.relG, "o", mfc="white", color=c, ms=6)
        fm = (lin.floppy_modes / lin.n_network).groupby(lin.gamma_target).mean().values
        axes[1].plot(x, fm, "o-", color=c, ms=4, label=f"lambda {lam:g}")
        lmp = df[(df.solver == "lammps") & np.isclose(df["lambda"], lam)]
        if len(lmp):
            steps = lmp[["steps_bulk", "steps_shear"]].max(axis=1)
            axes[2].semilogy(lmp.gamma, steps, "s-", color=c, ms=4, label=f"lambda {lam:g}")
            bad = lmp.status != "ok"
            axes[2].semilogy(lmp.gamma[bad], steps[bad], "s", mfc="white", color=c, ms=8)
    axes[0].axhline(1e-8, color="k", lw=0.5, ls=":")
    axes[0].set_ylabel("G (pure shear) / affine normal modulus")
    axes[0].set_title("modulus (open: status mechanism)")
    axes[1].set_ylabel("floppy modes per particle")
    axes[1].set_title("floppy modes (dense eigenvalues of A)")
    axes[1].plot([3, 4], [0.5, 0.0], "k:", lw=0.8)
    axes[1].text(3.05, 0.05, "Maxwell, lambda=0: 2 - gamma/2", fontsize=7)
    axes[2].set_ylabel("LAMMPS relaxation steps (max of bulk, shear)")
    axes[2].set_title("LAMMPS relaxation (open: not ok)")
    for ax in axes:
        ax.set_xlabel("coordination number gamma")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    if sample:
        fig.suptitle(sample, fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "fig_failure.png", dpi=120)
    plt.close(fig)


def fig_speed(sa, out: Path, n: int | None = None):
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for k, ((gamma, lam), d) in enumerate(sa.groupby(["gamma", "lambda"])):
        c = f"C{k}"
        lm = d[d.method.str.startswith("lammps ") & d.method.str.contains("steps")]
        ax.loglog(lm.wall_time_s, lm.error.clip(lower=1e-16), "s-", color=c, ms=4,
                  label=f"LAMMPS, n steps (gamma {gamma}, lambda {lam})")
        cv = d[d.method.str.startswith("lammps converged")]
        ax.loglog(cv.wall_time_s, cv.error.clip(lower=1e-16), "*", color=c, ms=12)
        th = d[d.method.str.startswith("theory") | d.method.str.startswith("discrete")]
        ax.loglog(th.wall_time_s.clip(lower=1e-6), th.error.clip(lower=1e-16), "^",
                  color=c, ms=6)
        ln = d[d.method == "linear"]
        ax.loglog(ln.wall_time_s, [1e-15] * len(ln), "o", color=c, ms=8)
    ax.plot([], [], "k^", label="theory (each formula; incl. tessellation)")
    ax.plot([], [], "ko", label="linear solve (the reference; drawn at 1e-15)")
    ax.plot([], [], "k*", label="LAMMPS to default residual")
    ax.set_xlabel("wall time (s)")
    ax.set_ylabel("max relative error of K, G vs linear")
    ax.set_title("speed vs accuracy" + (f", N = {n} disks" if n else ""))
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "fig_speed_accuracy.png", dpi=120)
    plt.close(fig)


def draw_moduli_figures(outdir: Path, df, pdt, sa, meta: dict) -> None:
    """Every figure of the study from its tables (``sweep``, ``packing_density``,
    ``speed_accuracy``) into ``outdir``."""
    sample = _sample(meta)
    if any(np.isclose(meta["lambdas"], 0.5)):
        _bounds_figure(df, 0.5, "K", outdir, "fig4_bulk_lambda0.5.png",
                       f"Fig. 4: bulk modulus, lambda = 0.5\n{sample}")
        _bounds_figure(df, 0.5, "G", outdir, "fig5_shear_lambda0.5.png",
                       f"Fig. 5: shear modulus, lambda = 0.5\n{sample}")
    fig3(pdt, outdir, n=meta.get("n_packing", meta["n"]))
    fig6(df, outdir, sample=sample)
    fig78(df, outdir, "K", "fig7_bulk_vs_gamma.png",
          f"Fig. 7: bulk modulus vs gamma\n{sample}")
    fig78(df, outdir, "G", "fig8_shear_vs_gamma.png",
          f"Fig. 8: shear modulus vs gamma\n{sample}")
    fig_failure(df, outdir, sample=sample)
    if sa is not None and len(sa):
        fig_speed(sa, outdir, n=meta.get("n_speed_accuracy", meta["n"]))


__all__ = ["draw_moduli_figures", "fig3", "fig6", "fig78", "fig_failure", "fig_speed"]
