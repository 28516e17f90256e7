"""Multi-frame analysis: per-frame stress, per-increment displacement gradients, totals.

Frames stream through: only the previous frame's network is kept, so a long dump never has
to fit in memory. Each increment is measured on the network of the frame it starts from.
Total deformation is composed exactly, F = prod_k (I + theta_k) (later increments on the
left); the additive sum of theta_k is kept too, as the first-order alternative.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterable

import numpy as np

from .errors import InputError
from .network import ContactNetwork
from .snapshot import Snapshot
from .tensor2 import Tensor2
from .strain import Increment, identity_residual
from .stress import contact_sums, stress_boundary, stress_internal


INCREMENT_COLUMNS = ["from", "to", "t_xx", "t_xy", "t_yx", "t_yy", "tb_xx", "tb_xy", "tb_yx",
                     "tb_yy", "identity_residual"]


@dataclass(frozen=True)
class FrameResult:
    """Per-frame results (stress tension positive)."""

    frame: int
    timestep: int
    area: float
    n_particles: int
    n_contacts: int
    n_rattlers: int
    coordination: float
    stress: Tensor2
    stress_boundary: Tensor2
    identity_residual: float
    cell: np.ndarray
    fabric: Tensor2 | None = None
    anisotropy: dict | None = None

    def as_dict(self) -> dict:
        gap = np.asarray(self.stress) - np.asarray(self.stress_boundary)
        d = {"frame": self.frame, "timestep": self.timestep, "area": self.area,
             "n_particles": self.n_particles, "n_contacts": self.n_contacts,
             "n_rattlers": self.n_rattlers, "coordination": self.coordination,
             "stress": self.stress.tolist(), "stress_boundary": self.stress_boundary.tolist(),
             # (8) - (4) = -(1/S) sum_p F_p X_p: zero in static equilibrium
             "stress_internal_minus_boundary": gap.tolist(),
             "identity_residual": self.identity_residual}
        if self.fabric is not None:
            d["fabric"] = self.fabric.tolist()
        if self.anisotropy is not None:
            d["anisotropy"] = {k: (None if not np.isfinite(v) else v)
                               for k, v in self.anisotropy.items()}
        return d


@dataclass(frozen=True)
class IncrementResult:
    """One increment: displacement gradient (19) and its boundary form (15)."""

    start: int          # timestep of the reference frame
    end: int            # timestep of the current frame
    displacement_gradient: Tensor2
    boundary_displacement_gradient: Tensor2
    identity_residual: float
    # walls: the wall box's own gradient diag(B1/B0 - 1, H1/H0 - 1), and the wall slip
    # (see dem_strain.boundary)
    box_displacement_gradient: Tensor2 | None = None
    wall_slip: Tensor2 | None = None

    def as_dict(self) -> dict:
        d = {"from": self.start, "to": self.end,
             "displacement_gradient": self.displacement_gradient.tolist(),
             "boundary_displacement_gradient": self.boundary_displacement_gradient.tolist(),
             "identity_residual": self.identity_residual}
        if self.wall_slip is not None:
            d["box_displacement_gradient"] = self.box_displacement_gradient.tolist()
            d["wall_slip"] = self.wall_slip.tolist()
        return d


def compose(gradients: Iterable) -> np.ndarray:
    """Exact total deformation gradient F = (I + theta_n) ... (I + theta_1)."""
    F = np.eye(2)
    for theta in gradients:
        F = (np.eye(2) + np.asarray(theta)) @ F
    return F


def log_strain(F) -> Tensor2:
    """Logarithmic (Hencky) strain 1/2 log(F F^T): diag(log B/B0, log H/H0) for the
    biaxial box of Kruyt & Rothenburg (1996), eq. (29)."""
    F = np.asarray(F, dtype=float)
    w, v = np.linalg.eigh(F @ F.T)
    if np.any(w <= 0):
        raise ValueError("deformation gradient is singular")
    return Tensor2((v * (0.5 * np.log(w))) @ v.T)


def shear_angle(F) -> float:
    """Shear angle alpha of the cell's sheared side, tan(alpha) = F_xy / F_yy; eq. (30)."""
    F = np.asarray(F, dtype=float)
    return float(np.arctan2(F[0, 1], F[1, 1]))


@dataclass
class TrajectoryResult:
    """Everything a trajectory analysis produced."""

    frames: list = field(default_factory=list)
    increments: list = field(default_factory=list)
    contact_tables: list = field(default_factory=list)  # with keep_contacts=True
    # how a parallel backend computed it (backend, workers, chunk size, timings); not results
    info: dict = field(default_factory=dict, repr=False)

    @property
    def deformation_gradient(self) -> np.ndarray:
        """Composed micro deformation gradient F = prod (I + theta_k)."""
        return compose(i.displacement_gradient for i in self.increments)

    @property
    def additive_gradient(self) -> np.ndarray:
        """First-order total: the plain sum of the increments' theta_k."""
        total = np.zeros((2, 2))
        for i in self.increments:
            total += np.asarray(i.displacement_gradient)
        return total

    @property
    def boundary_deformation_gradient(self) -> np.ndarray:
        return compose(i.boundary_displacement_gradient for i in self.increments)

    @property
    def box_deformation_gradient(self) -> np.ndarray | None:
        """Walls: the wall box's total diag(B/B0, H/H0), composed; None otherwise."""
        if not self.increments or self.increments[0].box_displacement_gradient is None:
            return None
        return compose(i.box_displacement_gradient for i in self.increments)

    def total(self) -> dict:
        F = self.deformation_gradient
        return {"deformation_gradient": F.tolist(), "log_strain": log_strain(F).tolist(),
                "shear_angle": shear_angle(F),
                "boundary_deformation_gradient": self.boundary_deformation_gradient.tolist(),
                "additive_displacement_gradient": self.additive_gradient.tolist(),
                **({} if self.box_deformation_gradient is None else
                   {"box_deformation_gradient": self.box_deformation_gradient.tolist()})}

    def as_dict(self) -> dict:
        return {"frames": [f.as_dict() for f in self.frames],
                "increments": [i.as_dict() for i in self.increments],
                "total": self.total()}

    def frames_table(self):
        """Per-frame results as a pandas DataFrame (one row per frame)."""
        import pandas as pd
        rows = []
        for f in self.frames:
            s, b = np.asarray(f.stress), np.asarray(f.stress_boundary)
            rows.append({"frame": f.frame, "timestep": f.timestep, "area": f.area,
                         "n_particles": f.n_particles, "n_contacts": f.n_contacts,
                         "n_rattlers": f.n_rattlers, "coordination": f.coordination,
                         "s_xx": s[0, 0], "s_xy": s[0, 1], "s_yx": s[1, 0], "s_yy": s[1, 1],
                         "sb_xx": b[0, 0], "sb_xy": b[0, 1], "sb_yx": b[1, 0], "sb_yy": b[1, 1],
                         "identity_residual": f.identity_residual})
        return pd.DataFrame(rows)

    def contacts_table(self):
        """Per-contact results of every increment as one pandas DataFrame.

        Columns ``from to`` (timesteps) then those of :func:`dem_strain.local.contacts_table`
        (ids, l, h, f on the increment's first frame; dl and its non-affine part). Needs
        ``Trajectory(keep_contacts=True)`` (or ``analyze(..., keep_contacts=True)``).
        """
        import pandas as pd
        if not self.contact_tables:
            if self.increments:
                raise ValueError("per-contact results were not kept: use keep_contacts=True")
            return pd.DataFrame()
        return pd.concat(self.contact_tables, ignore_index=True)

    def increments_table(self):
        """Per-increment displacement gradients as a pandas DataFrame."""
        import pandas as pd
        rows = []
        for i in self.increments:
            t, b = np.asarray(i.displacement_gradient), np.asarray(i.boundary_displacement_gradient)
            rows.append({"from": i.start, "to": i.end,
                         "t_xx": t[0, 0], "t_xy": t[0, 1], "t_yx": t[1, 0], "t_yy": t[1, 1],
                         "tb_xx": b[0, 0], "tb_xy": b[0, 1], "tb_yx": b[1, 0], "tb_yy": b[1, 1],
                         "identity_residual": i.identity_residual})
        # the columns also without a row (one frame): a CSV with a header, not an empty file
        return pd.DataFrame(rows, columns=INCREMENT_COLUMNS)


def analyze_frame(snapshot: Snapshot, network: ContactNetwork, index: int) -> FrameResult:
    """Per-frame stress (8) and (4), counts and identity (25) residual.

    Forces so large that a stress sum overflows float64 are an input error (InputError),
    never an infinite number in the results."""
    with np.errstate(over="ignore", invalid="ignore"):
        stress, boundary = stress_internal(snapshot), stress_boundary(snapshot)
        orientation = _orientation_statistics(snapshot)
    if not (np.all(np.isfinite(stress)) and np.all(np.isfinite(boundary))):
        f = snapshot.contacts.force
        biggest = float(np.abs(f).max()) if len(f) else 0.0
        raise InputError(f"the stress (8) overflows the float range (contact forces up to "
                         f"{biggest:.3g}): forces this large are not a granular state",
                         frame=index, timestep=int(snapshot.timestep))
    return FrameResult(frame=index, timestep=int(snapshot.timestep), area=snapshot.area,
                       n_particles=snapshot.n_particles, n_contacts=snapshot.n_contacts,
                       n_rattlers=network.n_rattlers, coordination=network.coordination,
                       stress=stress, stress_boundary=boundary,
                       identity_residual=identity_residual(network),
                       cell=snapshot.cell.matrix.copy(), **orientation)


def _orientation_statistics(snapshot: Snapshot) -> dict:
    """Fabric tensor and Fourier anisotropy of all contacts (empty without contacts).

    The same numbers as :func:`dem_strain.fabric.fabric_tensor` and
    :func:`dem_strain.fabric.anisotropy` (which define them), by closed forms that cost a
    few passes over the contacts: cos 2 phi = nx^2 - ny^2, sin 2 phi = 2 nx ny instead of
    atan2 and cos/sin, and the least-squares fits by their 3x3 / 2x2 normal equations
    instead of an SVD of the (M, 3) basis (the sums in one pass of the compiled kernel when
    there is one, :func:`dem_strain.stress.contact_sums`). Degenerate fits go to the fabric
    module.
    """
    m = snapshot.n_contacts
    if m < 3:
        return {}
    k = contact_sums(snapshot)  # the compiled kernel: one pass over the contacts
    if k is not None:
        sums = np.array([[k[8], k[9], k[10]], [k[9], k[11], k[12]], [k[10], k[12], k[13]]])
        rhs = np.array([[k[14], k[17]], [k[15], k[18]], [k[16], k[19]]])
        return _orientation_from_sums(snapshot, m, sums, rhs)
    # contiguous 1-D columns and dot products: at 10^4 contacts each numpy call costs more
    # than its arithmetic, and (M, 3) products go through strided BLAS
    branch = snapshot.contacts.branch
    l = snapshot.contact_vectors() if branch is None else None
    v = branch if branch is not None else l   # l = -branch: the signs cancel in c2, s2
    vx, vy = np.ascontiguousarray(v[:, 0]), np.ascontiguousarray(v[:, 1])
    force = snapshot.contacts.force
    fx, fy = np.ascontiguousarray(force[:, 0]), np.ascontiguousarray(force[:, 1])
    r2 = vx * vx
    r2 += vy * vy
    inv2 = 1.0 / r2
    c2 = vx * vx
    c2 -= vy * vy
    c2 *= inv2                                             # cos 2 phi
    s2 = vx * vy
    s2 *= 2.0 * inv2                                       # sin 2 phi
    inv = np.sqrt(inv2)
    if branch is not None:
        inv = -inv                                         # n = l / |l| = -branch / |branch|
    fn = fx * vx
    fn += fy * vy
    fn *= -inv                                             # fn = -f . n
    ft = fy * vx
    ft -= fx * vy
    ft *= inv                                              # ft = f . t, t = (-ny, nx)
    sc, ss = float(c2.sum()), float(s2.sum())
    scc, scs, sss = float(c2 @ c2), float(c2 @ s2), float(s2 @ s2)
    sums = np.array([[m, sc, ss], [sc, scc, scs], [ss, scs, sss]], dtype=float)
    rhs = np.array([[float(fn.sum()), float(ft.sum())], [float(c2 @ fn), float(c2 @ ft)],
                    [float(s2 @ fn), float(s2 @ ft)]])
    return _orientation_from_sums(snapshot, m, sums, rhs)


def _orientation_from_sums(snapshot: Snapshot, m: int, sums: np.ndarray,
                           rhs: np.ndarray) -> dict:
    """Fabric and anisotropy from the normal equations: ``sums`` = B^T B and ``rhs`` =
    B^T [fn ft] for the basis B = [1, cos 2 phi, sin 2 phi] of the contacts."""
    from .fabric import Anisotropy, second_harmonic, anisotropy, fabric_tensor
    fab = np.array([[0.5 * (1.0 + sums[0, 1] / m), 0.5 * sums[0, 2] / m],
                    [0.5 * sums[0, 2] / m, 0.5 * (1.0 - sums[0, 1] / m)]])
    if not (np.all(np.isfinite(sums)) and np.linalg.cond(sums) < 1e8):
        return {"fabric": fabric_tensor(snapshot.contact_vectors()),
                "anisotropy": anisotropy(snapshot).as_dict()}
    cn = np.linalg.solve(sums, rhs[:, 0])
    ct = np.linalg.solve(sums[1:, 1:], rhs[1:, 1])
    a, theta_a = second_harmonic(2 * (fab[0, 0] - fab[1, 1]), 4 * fab[0, 1])
    f0 = float(cn[0])
    amp_n, theta_n = second_harmonic(cn[1], cn[2])
    amp_t, theta_t = second_harmonic(-ct[1], ct[0])
    scale = f0 if f0 != 0 else np.nan
    an = Anisotropy(a=a, theta_a=theta_a, f0=f0, a_n=amp_n / scale, theta_n=theta_n,
                    a_t=amp_t / scale, theta_t=theta_t)
    return {"fabric": Tensor2(fab), "anisotropy": an.as_dict()}


class Trajectory:
    """Analyse a sequence of snapshots, frame by frame: the one analysis engine.

    ``add(snapshot)`` is the step: the frame's stress (8), (4) and identity (25), and the
    increment (19), (15) from the previous frame (measured on that frame's network).
    ``compute(snapshots)`` returns self after a loop over :meth:`add`. The dump reader
    (:func:`dem_strain.analyze`), the in-situ analysis of LAMMPS runs
    (:mod:`dem_strain.protocols.insitu`) and the benchmarks all go through it.

    Walls: ``wall_kinematics`` (default ``"box"``, the paper's box test; ``"particle"``)
    says how the boundary vertices move (:mod:`dem_strain.boundary`); each increment also
    records the box's gradient and the wall slip.
    ``on_frame(frame_result, increment_result_or_None)`` is called as each frame finishes,
    so callers can stream results to disk; ``on_increment(increment, increment_result)`` gets
    each computed :class:`Increment` (its network, Delta l, local fields). ``keep_contacts``
    stores the per-contact table of each increment (``result.contacts_table()``).
    ``progress``: a bar on stderr in :meth:`compute` (None: only when stderr is a terminal).

    A Trajectory pickles (with picklable callbacks, or none): what the next increment needs
    is the previous frame's network, so it can live in a worker process and go on there.
    """

    def __init__(self, method: str = "fast",
                 on_frame: Callable[[FrameResult, IncrementResult | None], None] | None = None,
                 *, on_increment: Callable[[Increment, IncrementResult], None] | None = None,
                 keep_contacts: bool = False, progress: bool | None = None,
                 wall_kinematics: str = "box"):
        self.method = method
        self.wall_kinematics = wall_kinematics
        self.on_frame = on_frame
        self.on_increment = on_increment
        self.keep_contacts = keep_contacts
        self.progress = progress
        self.result = TrajectoryResult()
        self.previous: ContactNetwork | None = None  # the last frame's network

    def add(self, snapshot: Snapshot) -> tuple[FrameResult, IncrementResult | None]:
        """Analyse the next frame: its :class:`FrameResult` (stress (8), (4), identity (25);
        Kruyt & Rothenburg 1996) and the :class:`IncrementResult` from the previous frame
        ((19), (15)), None for the first frame. Both are appended to :attr:`result` only
        once everything of the frame is computed, so an interrupted frame leaves no trace."""
        net = ContactNetwork(self.method).compute(snapshot)
        frame = analyze_frame(snapshot, net, len(self.result.frames))
        inc = None
        previous = self.previous
        if previous is not None:
            increment = Increment(previous, self.wall_kinematics).compute(snapshot)
            walled = snapshot.walls is not None
            inc = IncrementResult(
                start=int(previous.snapshot.timestep), end=int(snapshot.timestep),
                displacement_gradient=increment.displacement_gradient,
                boundary_displacement_gradient=increment.boundary_displacement_gradient,
                identity_residual=self.result.frames[-1].identity_residual,
                box_displacement_gradient=(increment.box_displacement_gradient if walled
                                           else None),
                wall_slip=increment.wall_slip if walled else None)
            table = None
            if self.keep_contacts:
                from .local import contacts_table
                table = contacts_table(previous, increment)
                table.insert(0, "to", inc.end)
                table.insert(0, "from", inc.start)
            if self.on_increment is not None:
                self.on_increment(increment, inc)
            self.result.increments.append(inc)
            if table is not None:
                self.result.contact_tables.append(table)
        self.result.frames.append(frame)
        self.previous = net
        if self.on_frame is not None:
            self.on_frame(frame, inc)
        return frame, inc

    def compute(self, snapshots: Iterable[Snapshot]) -> "Trajectory":
        """:meth:`add` every snapshot, in order; returns self."""
        from .progress import progress
        for snap in progress(snapshots, self.progress):
            self.add(snap)
        return self

    @property
    def frames(self) -> list:
        return self.result.frames

    @property
    def increments(self) -> list:
        return self.result.increments

    @property
    def deformation_gradient(self) -> np.ndarray:
        return self.result.deformation_gradient

    def as_dict(self) -> dict:
        return self.result.as_dict()


__all__ = ["Trajectory", "TrajectoryResult", "FrameResult", "IncrementResult",
           "INCREMENT_COLUMNS", "compose", "log_strain", "shear_angle", "analyze_frame"]
