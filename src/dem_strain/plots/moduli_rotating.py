"""Figures of the rotating bonded-disk study (:mod:`dem_strain.moduli.rotating_study`).

Markers are measurements (exact linear solves, LAMMPS); lines are theory. Every legend says
which is which.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


KN = 1.0


def _stamp(fig, df) -> None:
    """The sample behind the figure: disks per assembly and packings."""
    fig.text(0.995, 0.005, f"N = {int(df.n_particles.max())} disks, "
             f"{df.seed.nunique()} packing(s)", ha="right", va="bottom", fontsize=7)


def _sel(df, model, lam=None, gamma=None):
    d = df[df.model == model]
    if lam is not None:
        d = d[np.isclose(d["lambda"], lam)]
    if gamma is not None:
        d = d[np.isclose(d.gamma_target, gamma)]
    return d


def _by_gamma(d, col):
    g = d.groupby("gamma_target")
    return g["gamma"].mean().values, g[col].mean().values, g[col].std().fillna(0).values


def _vs_gamma(df, col: str, lam: float, path: Path, title: str) -> None:
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    for model, mk, c, lab in (("fixed", "o", "C0", "measured: non-rotating, linear solve"),
                              ("rotating", "s", "C3", "measured: rotating, linear solve")):
        d = _sel(df, model, lam)
        d = d[d.status == "ok"]
        if len(d):
            x, y, s = _by_gamma(d, col)
            ax.errorbar(x, y, yerr=s, fmt=mk, color=c, ms=5, label=lab)
    lmp = _sel(df, "lammps", lam)
    if len(lmp):
        ax.plot(lmp.gamma, lmp[col], "x", color="k", ms=8,
                label="measured: rotating, LAMMPS (midpoint law)")
    ref = _sel(df, "fixed", lam)
    for c, lab, sty in ((f"{col}_eps_meas", "theory: uniform strain (46)/(47), measured "
                         "geometry (approximation)", "C1-"),
                        (f"{col}_aff", "theory: uniform strain on the contacts, w = 0 "
                         "(upper bound, both)", "C1:"),
                        (f"{col}_relaxed_rot", "theory: uniform strain, rotations relaxed "
                         "(upper bound, rotating)", "C3:"),
                        (f"{col}_heu_ideal", "theory: heuristic (54)/(55), non-rotating",
                         "C7--")):
        if c in ref and len(ref):
            x, y, _ = _by_gamma(ref, c)
            ax.plot(x, y, sty, lw=1.2, label=lab)
    ax.set_xlabel("coordination number gamma")
    ax.set_ylabel(f"{col} / k_n")
    ax.set_ylim(bottom=0)
    ax.set_title(title)
    ax.legend(fontsize=6.5)
    fig.tight_layout()
    _stamp(fig, df)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _vs_lambda(df, gamma: float, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    for model, mk, c, lab in (("fixed", "o", "C0", "measured: non-rotating, linear solve"),
                              ("rotating", "s", "C3", "measured: rotating, linear solve")):
        d = _sel(df, model, gamma=gamma)
        d = d[d.status == "ok"]
        if len(d):
            g = d.groupby("lambda")
            ax.errorbar(g.G.mean().index, g.G.mean().values, yerr=g.G.std().fillna(0).values,
                        fmt=mk, color=c, ms=5, label=lab)
    ref = _sel(df, "fixed", gamma=gamma)
    if len(ref):
        g = ref.groupby("lambda")
        lam = g.G.mean().index.values
        for c, lab, sty in (("G_eps_meas", "theory: uniform strain (47), measured geometry",
                             "C1-"),
                            ("G_aff", "theory: uniform strain on the contacts, w = 0 "
                             "(upper bound)", "C1:"),
                            ("G_relaxed_rot", "theory: rotations relaxed (upper bound, "
                             "rotating)", "C3:"),
                            ("G_heu_ideal", "theory: (55), non-rotating", "C7--")):
            ax.plot(lam, g[c].mean().values, sty, lw=1.2, label=lab)
    ax.set_xlabel("lambda = k_t / k_n")
    ax.set_ylabel("G / k_n")
    ax.set_title(f"shear modulus vs lambda, gamma = {gamma:g}, with and without rotations")
    ax.legend(fontsize=6.5)
    fig.tight_layout()
    _stamp(fig, df)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _families(df, path: Path, lambdas=(0.05, 0.1, 0.25, 0.5, 1.0)) -> None:
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.6))
    for k, lam in enumerate(lambdas):
        c = f"C{k}"
        fx = _sel(df, "fixed", lam)
        rt = _sel(df, "rotating", lam)
        if not len(fx):
            continue
        x, y, _ = _by_gamma(fx[fx.status == "ok"], "G")
        a.plot(x, y, "o--", color=c, mfc="none", ms=4)
        xr, yr, _ = _by_gamma(rt[rt.status == "ok"], "G")
        a.plot(xr, yr, "s-", color=c, ms=4, label=f"lambda {lam:g}")
        j = fx.merge(rt, on=["seed", "gamma_target"], suffixes=("", "_rot"))
        j = j[(j.status == "ok") & (j.status_rot == "ok")]
        if len(j):
            j = j.assign(ratio=j.G_rot / j.G)
            g = j.groupby("gamma_target")
            b.plot(g.gamma.mean().values, g.ratio.mean().values, "s-", color=c, ms=4,
                   label=f"lambda {lam:g}")
    a.plot([], [], "ko--", mfc="none", label="non-rotating (measured)")
    a.plot([], [], "ks-", label="rotating (measured)")
    a.set_ylabel("G / k_n (linear solve)")
    a.set_title("shear modulus vs gamma, measured; open: non-rotating")
    b.set_ylabel("G rotating / G non-rotating (measured)")
    b.axhline(1.0, color="k", lw=0.6, ls=":")
    b.set_title("loss of shear stiffness from rotations")
    for ax in (a, b):
        ax.set_xlabel("coordination number gamma")
        ax.set_ylim(bottom=0)
        ax.legend(fontsize=7)
    fig.tight_layout()
    _stamp(fig, df)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _threshold(df, path: Path, lambdas=(0.0, 0.1, 0.5)) -> None:
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.6))
    for k, lam in enumerate(lambdas):
        c = f"C{k}"
        for model, mk, ls in (("fixed", "o", "--"), ("rotating", "s", "-")):
            d = _sel(df, model, lam)
            if not len(d):
                continue
            d = d.assign(rel=(d.G / d.affine_scale).clip(lower=1e-17),
                         fpp=d.floppy_modes / d.n_network)
            g = d.groupby("gamma_target")
            label = f"{model}, lambda {lam:g}"
            a.semilogy(g.gamma.mean().values, g.rel.median().values, mk + ls, color=c, ms=4,
                       mfc="none" if model == "fixed" else c, label=label)
            b.plot(g.gamma.mean().values, g.fpp.mean().values, mk + ls, color=c, ms=4,
                   mfc="none" if model == "fixed" else c, label=label)
    gg = np.linspace(2.9, 6.0, 50)
    b.plot(gg, np.maximum(3 - gg, 0), "k-", lw=0.8,
           label="theory (Maxwell): rotating, k_t > 0: 3 - gamma")
    b.plot(gg, 1 + np.maximum(2 - gg / 2, 0), "k:", lw=0.8,
           label="theory: rotating, k_t = 0: 1 (each rotation free) + 2 - gamma/2")
    b.plot(gg, np.maximum(2 - gg / 2, 0), "k--", lw=0.8,
           label="theory (Maxwell): non-rotating, k_t = 0: 2 - gamma/2")
    a.axhline(1e-8, color="k", lw=0.5, ls=":")
    a.axvline(3.0, color="C3", lw=0.6, ls=":")
    a.axvline(4.0, color="C0", lw=0.6, ls=":")
    a.set_ylabel("G / affine normal modulus (measured, median)")
    a.set_title("rigidity threshold: gamma = 3 rotating (k_t > 0), 4 at k_t = 0")
    b.set_ylabel("floppy modes per disk (measured: nullity - 2)")
    b.set_title("floppy modes, 3 dof per rotating disk")
    for ax in (a, b):
        ax.set_xlabel("coordination number gamma")
        ax.legend(fontsize=6.5)
    fig.tight_layout()
    _stamp(fig, df)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def draw_rotating(df, outdir: str | Path) -> list[Path]:
    """All figures of the rotating study from its table; returns the paths written."""
    out = Path(outdir)
    paths = []
    lams = df["lambda"].unique()
    if any(np.isclose(lams, 0.5)):
        paths.append(out / "figR1_bulk_rotating_lambda0.5.png")
        _vs_gamma(df, "K", 0.5, paths[-1], "bulk modulus, lambda = 0.5, with and without "
                  "rotations")
        paths.append(out / "figR2_shear_rotating_lambda0.5.png")
        _vs_gamma(df, "G", 0.5, paths[-1], "shear modulus, lambda = 0.5, with and without "
                  "rotations")
    gammas = df.gamma_target.unique()
    g0 = 5.12 if any(np.isclose(gammas, 5.12)) else float(sorted(gammas)[len(gammas) // 2])
    paths.append(out / "figR3_shear_rotating_vs_lambda.png")
    _vs_lambda(df, g0, paths[-1])
    paths.append(out / "figR4_shear_rotating_vs_gamma.png")
    _families(df, paths[-1])
    paths.append(out / "figR5_rotating_threshold.png")
    _threshold(df, paths[-1])
    return paths


__all__ = ["draw_rotating"]
