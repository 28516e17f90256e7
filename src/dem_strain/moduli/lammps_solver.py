"""The ``lammps`` solver: the same bonded network as LAMMPS bonds, rotations frozen (the
paper's disks) or integrated (``rotations=True``), loaded quasi-statically with the shipped
deck ``lammps_inputs/moduli.in``.

Per load (bulk: eps = e I, eq. (33); shear: eps = diag(e, -e), eq. (34)) one LAMMPS
instance runs the deck: read the data file, store the bond reference state (``run 0``),
map cell and particles by I + E (``change_box ... remap``), relax with ``fix viscous`` (and
``fix viscous/sphere`` for the spins) until the residual is below ftol (``fix halt``) or the
step budget is spent, ``write_data``. Then:

* stress: **LAMMPS's own bond forces**, through the bond virial it tallies at the last step
  (``compute pressure NULL virial``: bonds only, no kinetic part, over the current cell
  area; tension positive sigma = -P). bpm/rotational calls ``ev_tally_xyz`` with the full
  bond force, so this is the stress (8) of the forces LAMMPS integrated. The virial is used
  rather than per-bond forces because ``compute bond/local`` force columns are wrong for
  bpm/rotational in this wheel (NaN with newton bond on), and rather than per-atom forces
  because at equilibrium those are the residual, not the bond forces;
* strain: the relaxed data file is read back with
  :func:`dem_strain.readers.datafile.read_data` (what LAMMPS writes is what we analyse)
  and :class:`~dem_strain.strain.Increment` (19) between the input and the relaxed
  positions on the input's tessellated network gives the strain (equal to the cell's
  F1 F0^-1 - I);
* cross-check, non-rotating only: the linearised (31), (32) at the relaxed positions in
  numpy (``moduli_numpy``, ``fmax_numpy`` in the extras). The data file holds no
  orientations, so no such check exists with rotations.

Facts about ``bond_style bpm/rotational`` of the 22 Jul 2025 wheel that this relies on (each
is a test in tests/test_moduli_lammps.py): with quaternions frozen the bond force is
Kr (r - r0) along the bond plus Ks r acos(r0 . r / (|r0| |r|)) across it, i.e. Kr = k_n and
Ks = k_t to first order; its energy is not tallied (0), so ``minimize`` cannot use it; and
because the shear angle comes from acos of a dot product it is resolved only to about
sqrt(2 eps_mach) = 1.5e-8 rad: tangential forces below ~ Ks r 1.5e-8 are noise, so the
strain must be large enough (default e = 1e-3; the error from geometric nonlinearity is
O(e)) and ftol above that floor.

With rotations integrated the bond law, measured on two disks
(tests/test_moduli_rotating.py), is to first order the rotating law of
:mod:`.linear` with the contact point at the bond's MIDPOINT whatever the radii:
f_t = Ks (t . du - (|l|/2)(w_p + w_q)) and torque (|l|/2) f_t on each disk (bending and
twisting stiffnesses Kb = Kt = 0). No choice of Kr, Ks, Kt, Kb gives the radius-proportional
point for unequal disks: that law's energy k_t (s - delta (w_p - w_q))^2 / 2, with s the
midpoint shear and delta = |l| (r_p - r_q) / (2 (r_p + r_q)), has a cross term s (w_p - w_q)
that the bending spring Kb (w_p - w_q)^2 / 2 cannot make. So like is compared with like:
LAMMPS against the linear solve with ``contact_point="midpoint"``; the radius-proportional
law is the linear solver's alone (equal disks: the two coincide).

The same acos sets a floor on the residual (measured on two disks,
tests/test_moduli_lammps.py): the shear angle and the disks' relative rotation are known to
:func:`acos_resolution` (6e-8 rad near 0), so a bond whose angle ends within ~1e-7 rad of
zero (a chance event on a disordered network; every bond of a triangular lattice at
k_t = k_n) leaves its disks a residual ~1e-8 Ks |l| and its jitter drives the neighbours:
with rotations, rtol 1e-6 and e = 1e-3 (ftol 1e-9) the strict criterion was never met in
150000 steps on 2 of 15 400-disk networks at lambda = 1 (residual 2e-9 to 3e-8, on the two
disks of one bond with |gamma| = 3e-8 rad, and their neighbours). So (``run_deck``): the
relaxation runs in chunks of RESOLUTION_CHUNK steps; after the first, each disk's residual
may exceed ftol by the slack of its bonds' angle resolution (:class:`BondReference`), and
the disks whose slack exceeds ftol are overdamped (drag m / dt) so that they stop jittering.
The slack is ~1e-11 Ks |l| on a typical disk (angles ~1e-3 rad) and reaches 1e-9 Ks |l| only
on a disk with a bond within ~1e-6 rad of zero; a run that meets the strict criterion in its
first chunk (all the non-rotating ones measured) is unchanged.

Status: ``ok``; ``not-converged`` when a load's relaxation hits its step budget with
residual >= ftol plus the slack (the numbers are still reported, flagged); ``mechanism``
when a modulus is below what the residual can resolve, 100 rtol times the affine normal modulus
(1/4S) sum k_n |l|^2 (the linear solver's threshold is 1e-8), or when the network has
floppy modes (or they were not counted) and the linear solve of the same network says
``mechanism``: the relaxation meets ftol while a floppy mode, with no restoring force, is
left unrelaxed, so a vanishing modulus can stay above the threshold (``extra
["linear_status"]``: that answer, None when not asked).
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

from ..errors import InputError, LammpsError
from ..interrupts import lammps_section
from ..lammps_args import lammps_cmdargs
from ..lammps_env import import_lammps
from ..protocols.decks import deck_path
from ..readers.datafile import read_data
from ..snapshot import Snapshot
from ..strain import Increment
from .linear import (BondNetwork, LoadResult, ModuliResult, affine_scale, count_floppy_modes,
                     micro_tensors, modulus_from, MECHANISM_MODULUS)

DECK = "moduli"
LAMMPS_LOADS = {"bulk": np.eye(2), "shear": np.diag([1.0, -1.0])}


def default_dynamics(bn: BondNetwork, radii: np.ndarray, kn: float, kt: float):
    """Time step and drag for the relaxation, from the network (mass = pi r^2, density 1).

    dt = 0.3 / omega_max with omega_max^2 = 2 z_max k_n / m_min (z_max the largest bond
    count); drag = 2 m_mean omega_min (critical for the slowest mode), omega_min estimated as
    the lowest acoustic mode of the cell, (2 pi / L) sqrt(G_affine / rho).
    """
    from .theory import affine_moduli
    r = radii[bn.rows]
    m = np.pi * r ** 2
    deg = np.bincount(np.concatenate([bn.tail, bn.head]), minlength=len(bn.rows))
    omega_max = np.sqrt(2.0 * max(int(deg.max()), 1) * max(kn, kt) / m.min())
    g_aff = float(affine_moduli(bn.network, kn, kt)["G"])
    rho = float(m.sum()) / bn.area
    length = float(np.sqrt(bn.area))
    omega_min = 2 * np.pi / length * np.sqrt(max(g_aff, 1e-300) / rho)
    return 0.3 / omega_max, 2.0 * float(m.mean()) * omega_min


def default_load(kn: float, kt: float, eps: float | None, rtol: float | None,
                 rotations: bool = False):
    """Strain amplitude and residual tolerance (see :func:`solve_lammps`)."""
    lam = kt / kn
    if rtol is None:
        rtol = 1e-6 if lam == 0 or rotations else 1e-4
    if eps is None:
        eps = 1e-6 if lam == 0 else min(1e-3, max(1e-5, 1.5e-6 * lam / rtol))
    if not (rtol > 0):
        raise InputError(f"residual tolerance must be positive (got {rtol:g})")
    return float(eps), float(rtol)


# bpm/rotational's cosines (shear angle: r0 . rb / |r0||rb|; relative rotation: from a
# product of quaternions) carry a few roundings: measured on two disks, their angles are
# within acos_resolution(angle) with ACOS_ULPS = 8 (tests/test_moduli_lammps.py)
ACOS_ULPS = 8
# relaxation steps between two looks at the residual (the resolution slack is updated
# from the bonds' current angles at each look)
RESOLUTION_CHUNK = 5000


def acos_resolution(angle) -> np.ndarray:
    """How far an angle computed as ``acos(c)`` can be off when c carries ``ACOS_ULPS``
    roundings of eps_mach: sqrt(a^2 + 2 k eps) - |a| (k = ACOS_ULPS). At a = 0 this is
    sqrt(2 k eps) = 6e-8 rad, the floor below which the cosine rounds to 1; above it it
    falls as k eps / a (1.8e-9 rad at 1e-6 rad, 1.8e-12 at 1e-3)."""
    a = np.abs(np.asarray(angle, dtype=float))
    return np.sqrt(a * a + 2.0 * ACOS_ULPS * np.finfo(float).eps) - a


class BondReference:
    """The reference state bpm/rotational stores for each bond at its first ``run 0``: the
    two atom ids ordered as LAMMPS orders them (``small`` < ``large``) and
    r0 = x(small) - x(large) (minimum image).

    :meth:`slack` turns the bonds' current angles into the per-disk residual the bond style
    cannot resolve (module docstring: the acos floor)."""

    def __init__(self, snapshot: Snapshot):
        c = snapshot.contacts
        small, large = np.minimum(c.id1, c.id2), np.maximum(c.id1, c.id2)
        x = snapshot.positions[snapshot.index_of(small)] - snapshot.positions[
            snapshot.index_of(large)]
        self.small, self.large = small, large
        self.r0 = _minimum_image(x, snapshot.cell.matrix)

    def slack(self, ids, x, quat, radius, cell_matrix, ks: float, rotations: bool):
        """Per-atom slack (in the order of ``ids``) on the residual max(|F|, |torque|/r):
        sum over the atom's bonds of Ks |r| (d(gamma) + d(theta)/2), the first-order error
        of the bond's shear force when its shear angle gamma (between r0 and r seen from the
        ``large`` atom's frame) and the disks' relative rotation theta are known only to
        d = :func:`acos_resolution` (torque: the same times |r| / (2 radius)). theta enters
        only with ``rotations`` (frozen quaternions give an exactly zero relative rotation).
        Negligible (~1e-11 Ks |l| with angles ~1e-3 rad) except on a disk one of whose bonds
        has an angle within ~1e-5 rad of zero."""
        ids = np.asarray(ids, dtype=np.int64)
        where = np.full(int(ids.max()) + 1, -1, np.int64)
        where[ids] = np.arange(len(ids))
        a, b = where[self.small], where[self.large]
        r = _minimum_image(x[a] - x[b], cell_matrix)
        w = 2.0 * np.arctan2(quat[:, 3], quat[:, 0])     # rotation about z of each disk
        c, s = np.cos(w[b]), np.sin(w[b])
        rb = np.column_stack([c * r[:, 0] + s * r[:, 1], -s * r[:, 0] + c * r[:, 1]])
        gamma = np.arctan2(self.r0[:, 0] * rb[:, 1] - self.r0[:, 1] * rb[:, 0],
                           np.einsum("ij,ij->i", self.r0, rb))
        err = acos_resolution(gamma)
        if rotations:
            err = err + 0.5 * acos_resolution(w[a] - w[b])
        length = np.linalg.norm(r, axis=1)
        df = ks * length * err
        force = np.bincount(a, df, len(ids)) + np.bincount(b, df, len(ids))
        torque = (np.bincount(a, 0.5 * length * df / radius[a], len(ids))
                  + np.bincount(b, 0.5 * length * df / radius[b], len(ids)))
        return np.maximum(force, torque) if rotations else force


def _minimum_image(d: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Vectors d (n, 2) to their nearest periodic images in the cell whose columns are h."""
    f = np.linalg.solve(h, d.T)
    return (h @ (f - np.round(f))).T


def run_deck(data: str | os.PathLike, kn: float, kt: float, load: str, eps: float,
             ftol: float, steps: int, dt: float, damp: float, out_prefix: str,
             check: int = 50, rotate: bool = False, damp_rot: float = 0.0,
             reference: BondReference | None = None,
             chunk: int = RESOLUTION_CHUNK) -> dict:
    """Run ``moduli.in`` once through the lammps module; returns steps taken, LAMMPS's own
    residual (max |F|, and max |torque| / radius with rotations) at the end, the bond
    virial stress it tallied at the last step (tension positive: sigma = -P of ``compute
    pressure NULL virial``; a 2x2 array over the current cell area; LAMMPS keeps six
    virial components and its xy is sum r_x f_y, i.e. sigma_yx, stored in both off-diagonal
    places: only the diagonal enters K (33) and G (34)) and the path of the relaxed data
    file.

    With ``reference`` (the bonds' stored state, :class:`BondReference`) the relaxation
    stops when every disk's residual is below ftol plus the slack of its bonds' angle
    resolution (:meth:`BondReference.slack`; ``excess`` = max over disks of residual -
    slack): the deck runs ``chunk`` steps with the strict criterion (slack 0), then, while
    not converged and within ``steps``, the slack is set from the current angles (per-atom
    ``d_slack`` of the deck) and another ``chunk`` steps run. Without it the criterion is
    the strict max residual < ftol over the whole budget."""
    lammps = import_lammps()
    first = int(steps) if reference is None else min(int(steps), int(chunk))
    # the data file is linked and the output prefix written under plain names in a private
    # folder: LAMMPS reads a .gz data file through a shell (lammps_args module doc)
    variables = {"data": Path(data), "kn": float(kn), "kt": float(kt), "load": load,
                 "eps": float(eps), "ftol": float(ftol), "steps": first,
                 "dt": float(dt), "damp": float(damp), "out": Path(out_prefix),
                 "check": int(check), "thermo_every": max(first, 1),
                 "rotate": 1 if rotate else 0, "damp_rot": float(damp_rot)}
    args, route = lammps_cmdargs(variables, ["-log", "none", "-screen", "none"])
    ok = False
    try:
        try:
            lmp = lammps.lammps(cmdargs=args)
        except Exception as exc:  # the wrapper raises a bare Exception
            raise LammpsError(f"cannot start LAMMPS: {exc}") from None
        try:
            try:
                with lammps_section(lmp):  # a signal stops the relaxation (interrupts)
                    lmp.file(os.fspath(deck_path(DECK)))
                    state = _residual(lmp, rotate)
                    slack = np.zeros(len(state["ids"]))
                    done = first
                    if reference is not None:
                        lmp.command("group noisy empty")
                    while (reference is not None and done < steps
                           and (state["residual"] - slack).max() >= ftol):
                        slack = reference.slack(state["ids"], state["x"], state["quat"],
                                                state["radius"], state["cell"], kt, rotate)
                        lmp.numpy.extract_atom("d_slack")[:len(slack)] = slack
                        _quench_noisy(lmp, state, slack, ftol, dt, rotate)
                        more = min(int(chunk), int(steps) - done)
                        lmp.command(f"run {more}")
                        done += more
                        state = _residual(lmp, rotate)
                        # the slack the halt used, in this step's atom order
                        slack = np.array(lmp.numpy.extract_atom("d_slack")[:len(slack)])
                    if done > first:   # the deck wrote the state after its first chunk
                        lmp.command("write_data ${out}.data nofix")
            except Exception as exc:
                raise LammpsError(f"moduli deck failed ({load}): {route.translate(str(exc))}",
                                  file=os.fspath(data)) from None
            step = int(lmp.extract_global("ntimestep"))
            # the virial the thermo output of the last step invoked (pxx pyy pzz pxy pxz pyz)
            pv = np.array(lmp.numpy.extract_compute("pv", 0, 1), dtype=float)
        finally:
            lmp.close()
        ok = True
    finally:
        route.close(keep=ok)  # moves OUT.data to out_prefix.data
    stress = -np.array([[pv[0], pv[3]], [pv[3], pv[1]]])
    res = state["residual"]
    fmax = float(state["force"].max()) if len(res) else 0.0
    tmax = float(state["torque"].max()) if len(res) else 0.0
    return {"steps": step, "fmax_lammps": float(res.max()) if len(res) else 0.0,
            "force_max": fmax, "torque_max_over_r": tmax, "stress": stress,
            "excess": float((res - slack).max()) if len(res) else 0.0,
            "slack_max": float(slack.max()) if len(res) else 0.0,
            "slack_disks": int((slack > ftol).sum()),
            "data": out_prefix + ".data"}


def _quench_noisy(lmp, state: dict, slack: np.ndarray, ftol: float, dt: float,
                  rotate: bool) -> None:
    """Overdamp the disks whose slack exceeds ftol (a bond at the acos floor): drag m / dt
    (and I / dt on the spin), so that the quantised force of that bond moves them by
    ~F dt^2 / m a step instead of driving an oscillation that the neighbours feel."""
    noisy = slack > ftol
    lmp.command("group noisy clear")
    if not noisy.any():
        return
    r = state["radius"][noisy]
    m = np.pi * r ** 2          # density 1 per unit area (the deck's set density/disc 1)
    lmp.command("group noisy id " + " ".join(str(int(i)) for i in state["ids"][noisy]))
    # fixes redefined under the same ID replace the previous ones
    lmp.command(f"fix quench noisy viscous {float(m.min() / dt)!r}")
    if rotate:
        lmp.command(f"fix quench_spin noisy viscous/sphere "
                    f"{float((0.5 * m * r * r).min() / dt)!r}")


def _residual(lmp, rotate: bool) -> dict:
    """LAMMPS's per-disk residual now: |F|, |torque| / radius (0 without rotations) and
    their max, with ids, positions, quaternions, radii and the cell for the slack."""
    n = int(lmp.extract_global("nlocal"))
    f = np.array(lmp.numpy.extract_atom("f")[:n, :2], dtype=float)
    radius = np.array(lmp.numpy.extract_atom("radius")[:n], dtype=float)
    force = np.sqrt((f ** 2).sum(axis=1))
    torque = np.abs(np.array(lmp.numpy.extract_atom("torque")[:n, 2], dtype=float)) / radius
    lo, hi, xy = lmp.extract_box()[:3]
    cell = np.array([[hi[0] - lo[0], xy], [0.0, hi[1] - lo[1]]])
    return {"ids": np.array(lmp.numpy.extract_atom("id")[:n], dtype=np.int64),
            "x": np.array(lmp.numpy.extract_atom("x")[:n, :2], dtype=float),
            "quat": np.array(lmp.numpy.extract_atom("quat")[:n], dtype=float),
            "radius": radius, "cell": cell, "force": force, "torque": torque,
            "residual": np.maximum(force, torque) if rotate else force}


def solve_lammps(source: str | os.PathLike | Snapshot, kn: float, kt: float, *,
                 eps: float | None = None, rtol: float | None = None, steps: int = 200000,
                 dt: float | None = None, damp: float | None = None,
                 workdir: str | os.PathLike | None = None, count_floppy: bool = True,
                 keep_files: bool = False, rotations: bool = False,
                 central: bool = True, resolution_slack: bool = True) -> ModuliResult:
    """K and G of a bonded network by LAMMPS (module docstring).

    ``source``: a LAMMPS data file (atom_style bpm/sphere with Bonds) or a Snapshot whose
    contacts are the bonds (written to a data file first). ``ftol = rtol k_n e l0`` (l0 the
    mean bond length): the residual force relative to a typical bond force.

    Defaults (:func:`default_load`, measured in tests/test_moduli_lammps.py): lambda = 0 has
    no shear-angle floor, so e = 1e-6 (geometric nonlinearity negligible even next to the
    rigidity threshold, where non-affine motion is large) and rtol = 1e-6; lambda > 0 needs
    the tangential force well above the acos floor Ks r 1.5e-8: e = min(1e-3, max(1e-5,
    1.5e-6 lambda / rtol)) with rtol = 1e-4, or rtol = 1e-6 with ``rotations``: rotating
    disks are isostatic at gamma = 3, and their soft networks near it leave 1 % to 40 % in G
    at rtol 1e-4 (tests/test_moduli_rotating_lammps.py).

    ``central``: load each case at +e and at -e and take the moduli from the differences
    of stress and strain (a central difference: the O(e) geometric nonlinearity of the
    finite strain and of the current-configuration virial cancels, leaving O(e^2));
    False loads at +e only (half the LAMMPS runs).

    ``rotations``: integrate the disk rotations (fix nve/bpm/sphere disc, spin drag fix
    viscous/sphere with the same relaxation time as the translational drag). The bond law
    is then the rotating law with the contact point at the bond's midpoint (module
    docstring); the floppy modes are those of that 3-dof stiffness matrix.

    ``resolution_slack``: converged means every disk's residual is below ftol plus the
    slack of its bonds' angle resolution (:meth:`BondReference.slack`, :func:`run_deck`);
    False: the strict max residual < ftol, which a bond whose shear angle or relative
    rotation ends within ~1e-7 rad of zero makes unreachable when rtol k_n e < 6e-8 k_t
    (measured: 400 disks, gamma 3.75 and 5 at lambda 1, rtol 1e-6, e 1e-3: the residual
    stays at 2e-9 to 3e-8 against ftol 1e-9 for 150000 steps, on the two disks of one such
    bond).
    """
    from .assemblies import write_snapshot_data
    from .theory import check_stiffness
    kn, kt = check_stiffness(kn, kt)
    eps, rtol = default_load(kn, kt, eps, rtol, rotations)
    if not (0 < eps < 0.05):
        raise InputError(f"strain amplitude must be in (0, 0.05) (got {eps:g})")
    t0 = time.perf_counter()
    tmp = None
    if workdir is None:
        tmp = tempfile.TemporaryDirectory(prefix="dem_strain_moduli_")
        workdir = tmp.name
    work = Path(workdir)
    work.mkdir(parents=True, exist_ok=True)
    try:
        if isinstance(source, Snapshot):
            data_path = work / "network.data"
            write_snapshot_data(data_path, source)
        else:
            data_path = Path(source)
        ref = read_data(data_path).snapshot()
        if ref.radii is None:
            raise InputError("data file has no diameters (atom style bpm/sphere needed)",
                             file=os.fspath(data_path))
        bn = BondNetwork.from_snapshot(ref)
        dt0, damp0 = default_dynamics(bn, ref.radii, kn, kt)
        dt = dt0 if dt is None else float(dt)
        damp = damp0 if damp is None else float(damp)
        l0 = float(np.linalg.norm(bn.l, axis=1).mean())
        ftol = rtol * kn * eps * l0
        # spin drag with the translational drag's relaxation time: I / damp_rot = m / damp
        damp_rot = damp * 0.5 * float(np.mean(ref.radii[bn.rows] ** 2))
        reference = BondReference(ref) if resolution_slack else None
        Kc = bn.contact_stiffness(kn, kt)
        loads, runs = {}, {}
        signs = (1.0, -1.0) if central else (1.0,)
        for name, grad in LAMMPS_LOADS.items():
            key = "bulk" if name == "bulk" else "pure_shear"
            per_sign = []
            for sign in signs:
                tag = name if sign > 0 else f"{name}_minus"
                prefix = os.fspath(work / f"relaxed_{tag}")
                run = run_deck(data_path, kn, kt, name, sign * eps, ftol, steps, dt, damp,
                               prefix, rotate=rotations, damp_rot=damp_rot,
                               reference=reference)
                cur = read_data(run["data"]).snapshot()
                inc = Increment(bn.network).compute(cur)
                run["strain"] = np.asarray(inc.strain)
                if not rotations:
                    # cross-check: the linearised (31), (32) at LAMMPS's positions, in numpy
                    dl = inc.relative_displacements
                    f = np.einsum("cij,cj->ci", Kc, dl)
                    net = np.zeros((len(bn.rows), 2))
                    np.add.at(net, bn.tail, f)
                    np.add.at(net, bn.head, -f)
                    run["stress_numpy"], _ = micro_tensors(bn, None, None, f,
                                                           relative_displacements=dl)
                    run["fmax_numpy"] = float(np.sqrt((net ** 2).sum(axis=1)).max())
                if not keep_files:
                    Path(run["data"]).unlink(missing_ok=True)
                per_sign.append(run)
            # the stress is LAMMPS's own: the bond virial it tallied (sigma = -P); with
            # central differences, half the difference of the +e and -e states
            w = [sign / len(signs) for sign in signs]
            sigma = sum(wk * r["stress"] for wk, r in zip(w, per_sign))
            strain = sum(wk * r["strain"] for wk, r in zip(w, per_sign))
            mod = modulus_from(key, sigma, strain)
            run = {"steps": max(r["steps"] for r in per_sign),
                   "fmax_lammps": max(r["fmax_lammps"] for r in per_sign),
                   "torque_max_over_r": max(r["torque_max_over_r"] for r in per_sign),
                   "excess": max(r["excess"] for r in per_sign),
                   "slack_max": max(r["slack_max"] for r in per_sign),
                   "slack_disks": max(r["slack_disks"] for r in per_sign),
                   "ftol": ftol}
            if not rotations:
                sig_np = sum(wk * r["stress_numpy"] for wk, r in zip(w, per_sign))
                run["modulus_numpy"] = modulus_from(key, sig_np, strain)
                run["fmax_numpy"] = max(r["fmax_numpy"] for r in per_sign)
            run["converged"] = run["excess"] < ftol
            loads[key] = LoadResult(name=key, gradient=eps * grad, stress=sigma, strain=strain,
                                    modulus=mod, residual=run["fmax_lammps"] / (kn * eps * l0))
            runs[name] = run
        scale = affine_scale(bn, kn)
        moduli = [loads["bulk"].modulus, loads["pure_shear"].modulus]
        if not all(r["converged"] for r in runs.values()):
            status = "not-converged"
        elif any(not np.isfinite(m) or m < max(MECHANISM_MODULUS, 100 * rtol) * scale
                 for m in moduli):
            status = "mechanism"
        else:
            status = "ok"
        if count_floppy:
            A = (bn.rotating_stiffness_matrix(kn, kt, "midpoint") if rotations
                 else bn.stiffness_matrix(kn, kt))
            floppy = count_floppy_modes(A)
        else:
            floppy = None
        linear_status = None
        if status == "ok" and floppy != 0:
            # Floppy modes (or not counted): the relaxation's residual met ftol, yet along a
            # floppy mode there is no restoring force to finish it, so a modulus that
            # vanishes can stay well above the threshold (measured: 80 disks, gamma 3.8,
            # k_t = 0: K 1.4e-3 here against 1e-15 by the linear solve, which counted 6
            # floppy modes). Whether they carry the load is the linear theory's answer.
            from .linear import solve_linear
            linear_status = solve_linear(ref, kn, kt, count_floppy=False, network=bn,
                                         rotations=rotations,
                                         contact_point="midpoint").status
            if linear_status == "mechanism":
                status = "mechanism"
        extra = {"steps": {k: r["steps"] for k, r in runs.items()},
                 "fmax_lammps": {k: r["fmax_lammps"] for k, r in runs.items()},
                 "torque_max_over_r": {k: r["torque_max_over_r"] for k, r in runs.items()},
                 "slack_max": {k: r["slack_max"] for k, r in runs.items()},
                 "slack_disks": {k: r["slack_disks"] for k, r in runs.items()},
                 "ftol": ftol, "eps": eps, "dt": dt, "damp": damp, "step_budget": steps,
                 "stress_source": "LAMMPS bond virial (compute pressure NULL virial), "
                                  "sigma = -P",
                 "central_difference": bool(central),
                 "rotations": bool(rotations),
                 # the linear solve's status, asked when the network has floppy modes
                 "linear_status": linear_status}
        if rotations:
            extra.update({"contact_point": "midpoint", "dof_per_particle": 3,
                          "damp_rot": damp_rot})
        else:
            extra["fmax_numpy"] = {k: r["fmax_numpy"] for k, r in runs.items()}
            extra["moduli_numpy"] = {k: r["modulus_numpy"] for k, r in runs.items()}
        return ModuliResult(solver="lammps", K=loads["bulk"].modulus,
                            G=loads["pure_shear"].modulus, status=status,
                            gamma=bn.network.coordination, n_particles=ref.n_particles,
                            n_bonds=ref.n_contacts, n_rattlers=bn.network.n_rattlers,
                            floppy_modes=floppy, wall_time_s=time.perf_counter() - t0,
                            loads=loads, extra=extra)
    finally:
        if tmp is not None:
            tmp.cleanup()


__all__ = ["DECK", "LAMMPS_LOADS", "default_dynamics", "default_load", "run_deck", "solve_lammps"]
