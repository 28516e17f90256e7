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
# with walls, after those: the wall box's own gradient and the wall slip
WALL_INCREMENT_COLUMNS = [f"{name}_{ij}" for name in ("box", "slip")
                          for ij in ("xx", "xy", "yx", "yy")]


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
    periodic: bool = False  # a periodic cell: (15) is the cell's own H1 H0^-1 - I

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
        """Per-increment displacement gradients as a pandas DataFrame: (19) ``t_*``, (15)
        ``tb_*``; with walls also the wall box's own gradient ``box_*`` and the wall slip
        ``slip_*`` (as the JSON's ``box_displacement_gradient`` and ``wall_slip``)."""
        import pandas as pd
        rows = []
        walled = any(i.wall_slip is not None for i in self.increments)
        for i in self.increments:
            t, b = np.asarray(i.displacement_gradient), np.asarray(i.boundary_displacement_gradient)
            row = {"from": i.start, "to": i.end,
                   "t_xx": t[0, 0], "t_xy": t[0, 1], "t_yx": t[1, 0], "t_yy": t[1, 1],
                   "tb_xx": b[0, 0], "tb_xy": b[0, 1], "tb_yx": b[1, 0], "tb_yy": b[1, 1],
                   "identity_residual": i.identity_residual}
            if walled:
                for name, m in (("box", i.box_displacement_gradient), ("slip", i.wall_slip)):
                    m = np.asarray(m)
                    row.update({f"{name}_xx": m[0, 0], f"{name}_xy": m[0, 1],
                                f"{name}_yx": m[1, 0], f"{name}_yy": m[1, 1]})
            rows.append(row)
        columns = INCREMENT_COLUMNS + (WALL_INCREMENT_COLUMNS if walled else [])
        # the columns also without a row (one frame): a CSV with a header, not an empty file
        return pd.DataFrame(rows, columns=columns)

    def largest_micro_minus_box(self, relative: bool = False) -> float | None:
        """max |(19) - the box's own gradient| over every increment's entries (``relative``:
        each increment's divided by its box gradient's largest entry): the paper's box test
        (29) per increment, round-off in a periodic cell and between walls under the box
        kinematics; None without increments or for a free assembly (no box)."""
        worst = None
        for i in self.increments:
            box = i.boundary_displacement_gradient if i.periodic else i.box_displacement_gradient
            if box is None:
                return None
            box = np.asarray(box)
            gap = float(np.abs(np.asarray(i.displacement_gradient) - box).max())
            if relative:
                scale = float(np.abs(box).max())
                gap = gap / scale if scale > 0 else (0.0 if gap == 0 else float("inf"))
            worst = gap if worst is None else max(worst, gap)
        return worst


def analyze_frame(snapshot: Snapshot, network: ContactNetwork, index: int, *,
                  identity: float | None = None,
                  measured: "MeasuredFrame | None" = None) -> FrameResult:
    """Per-frame stress (8) and (4), counts and identity (25) residual (``identity``: the
    network's, when already computed; ``measured``: :func:`measure_frame` of ``snapshot``,
    when already computed).

    Forces so large that a stress sum overflows float64 are an input error (InputError),
    never an infinite number in the results."""
    area = assembly_area(snapshot, network)
    if measured is None or measured.snapshot is not snapshot or measured.area != area:
        measured = measure_frame(snapshot, index, area)
    return FrameResult(frame=index, timestep=int(snapshot.timestep), area=area,
                       n_particles=snapshot.n_particles, n_contacts=snapshot.n_contacts,
                       n_rattlers=network.n_rattlers, coordination=network.coordination,
                       stress=measured.stress, stress_boundary=measured.stress_boundary,
                       identity_residual=(identity_residual(network) if identity is None
                                          else identity),
                       cell=snapshot.cell.matrix.copy(), **measured.orientation)


def assembly_area(snapshot: Snapshot, network: ContactNetwork) -> float:
    """The area S of the frame's stresses (8), (4): the cell or the wall box
    (:attr:`Snapshot.area`); for a free assembly, whose dump box may be any size, its
    network's area (inside the boundary polygon: the S of the strain (19) and of (25))."""
    return network.area if snapshot.is_free else snapshot.area


@dataclass(frozen=True)
class MeasuredFrame:
    """What :func:`measure_frame` computed of a snapshot: the stresses and the
    orientation statistics (fabric, anisotropy)."""

    snapshot: Snapshot
    stress: Tensor2
    stress_boundary: Tensor2
    orientation: dict
    area: float


def measure_frame(snapshot: Snapshot, index: int, area: float | None = None) -> MeasuredFrame:
    """The part of a frame's analysis that needs its forces and no network: the stress (8)
    (Kruyt & Rothenburg 1996) from the contacts, (4) from the boundary, the fabric and the
    anisotropy. Reads the snapshot only, so it may run in another thread (the LAMMPS runner's
    overlapped frames do). ``index``: the frame's number, for the error of forces so large
    that a stress sum overflows float64 (an InputError, never an infinite number). ``area``:
    the S of the stresses, default :attr:`Snapshot.area` (a free assembly's is its network's:
    :func:`analyze_frame` measures such a frame again with it)."""
    if area is None:
        area = snapshot.area
    with np.errstate(over="ignore", invalid="ignore"):
        stress, boundary = stress_internal(snapshot, area), stress_boundary(snapshot, area)
        orientation = _orientation_statistics(snapshot)
    if not (np.all(np.isfinite(stress)) and np.all(np.isfinite(boundary))):
        f = snapshot.contacts.force
        biggest = float(np.abs(f).max()) if len(f) else 0.0
        raise InputError(f"the stress (8) overflows the float range (contact forces up to "
                         f"{biggest:.3g}): forces this large are not a granular state",
                         frame=index, timestep=int(snapshot.timestep))
    return MeasuredFrame(snapshot, stress, boundary, orientation, area)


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


def _normal_equations(sums: np.ndarray, rhs: np.ndarray):
    """(cn, ct): the solutions of ``sums`` cn = rhs[:, 0] (normal forces: 1, cos 2 phi,
    sin 2 phi) and ``sums[1:, 1:]`` ct = rhs[1:, 1] (tangential forces: cos, sin), by
    Cramer's rule: a numpy solve of a 3x3 costs ~20 us in calls, more than the frame's sums
    at 10^4 contacts. None when ``sums`` is not finite or may be ill-conditioned, and the
    caller falls back to the SVD fits: ``sums`` = B^T B is symmetric positive
    semi-definite, with a condition number at most trace^3 / det (lambda_max <= trace,
    lambda_min >= det / lambda_max^2), so trace^3 / det < 1e8 keeps both solves (the 2x2
    is a principal block: no worse conditioned) within cond < 1e8."""
    (a, b, c), (_, d, e), (_, _, f) = sums.tolist()
    if not np.all(np.isfinite(sums)):
        return None
    # cofactors of the symmetric matrix [[a, b, c], [b, d, e], [c, e, f]]
    c00, c01, c02 = d * f - e * e, c * e - b * f, b * e - c * d
    det = a * c00 + b * c01 + c * c02
    trace = a + d + f
    if not (det > 0.0 and trace ** 3 < 1e8 * det):
        return None
    c11, c12, c22 = a * f - c * c, b * c - a * e, a * d - b * b
    r0, r1, r2 = rhs[:, 0].tolist()
    cn = np.array([c00 * r0 + c01 * r1 + c02 * r2, c01 * r0 + c11 * r1 + c12 * r2,
                   c02 * r0 + c12 * r1 + c22 * r2]) / det
    t1, t2 = rhs[1, 1], rhs[2, 1]
    det2 = c00  # of [[d, e], [e, f]]: positive, and no worse conditioned than sums
    ct = np.array([f * t1 - e * t2, d * t2 - e * t1]) / det2
    return cn, ct


def _orientation_from_sums(snapshot: Snapshot, m: int, sums: np.ndarray,
                           rhs: np.ndarray) -> dict:
    """Fabric and anisotropy from the normal equations: ``sums`` = B^T B and ``rhs`` =
    B^T [fn ft] for the basis B = [1, cos 2 phi, sin 2 phi] of the contacts."""
    from .fabric import Anisotropy, second_harmonic, anisotropy, fabric_tensor
    fab = np.array([[0.5 * (1.0 + sums[0, 1] / m), 0.5 * sums[0, 2] / m],
                    [0.5 * sums[0, 2] / m, 0.5 * (1.0 - sums[0, 1] / m)]])
    solved = _normal_equations(sums, rhs)
    if solved is None:
        return {"fabric": fabric_tensor(snapshot.contact_vectors()),
                "anisotropy": anisotropy(snapshot).as_dict()}
    cn, ct = solved
    a, theta_a = second_harmonic(2 * (fab[0, 0] - fab[1, 1]), 4 * fab[0, 1])
    f0 = float(cn[0])
    amp_n, theta_n = second_harmonic(cn[1], cn[2])
    amp_t, theta_t = second_harmonic(-ct[1], ct[0])
    scale = f0 if f0 != 0 else np.nan
    an = Anisotropy(a=a, theta_a=theta_a, f0=f0, a_n=amp_n / scale, theta_n=theta_n,
                    a_t=amp_t / scale, theta_t=theta_t)
    return {"fabric": Tensor2(fab), "anisotropy": an.as_dict()}


@dataclass(frozen=True)
class BegunFrame:
    """What :meth:`Trajectory.begin` computed of a frame: the snapshot it was computed on,
    its network, the increment from the previous frame (None for the first) and the
    network's identity (25) residual."""

    snapshot: Snapshot
    network: ContactNetwork
    increment: Increment | None
    identity_residual: float

    def same_geometry(self, other: Snapshot) -> bool:
        """Whether ``other`` has, to the bit, everything :meth:`Trajectory.begin` read of
        :attr:`snapshot`: ids, positions, radii, image flags, cell, walls and wall
        contacts, the contacts' pairs and their image shifts."""
        a, b = self.snapshot, other
        if a.timestep != b.timestep or a.n_particles != b.n_particles or (
                a.n_contacts != b.n_contacts) or a.cell.periodic != b.cell.periodic:
            return False
        if not (_equal(a.ids, b.ids) and _equal(a.positions, b.positions)
                and _equal(a.radii, b.radii) and _equal(a.image, b.image)
                and _equal(a.cell.matrix, b.cell.matrix) and _equal(a.cell.origin, b.cell.origin)
                and _equal(a.contacts.id1, b.contacts.id1)
                and _equal(a.contacts.id2, b.contacts.id2)):
            return False
        if (a.walls is None) != (b.walls is None) or (
                (a.wall_contacts is None) != (b.wall_contacts is None)):
            return False
        if a.walls is not None and a.walls != b.walls:
            return False
        if a.wall_contacts is not None:
            wa, wb = a.wall_contacts, b.wall_contacts
            if not (_equal(wa.particle, wb.particle) and _equal(wa.point, wb.point)
                    and _equal(wa.wall, wb.wall)):
                return False
        try:
            return _equal(a.contact_shifts(), b.contact_shifts())
        except InputError:
            return False  # b's own check names the problem when b is analysed

    def rebound(self, snapshot: Snapshot) -> "BegunFrame":
        """The same results, held against ``snapshot`` (of the same geometry) instead."""
        self.network._rebind(snapshot)
        increment = self.increment
        if increment is not None:
            increment._rebind(self.snapshot, snapshot)
        return BegunFrame(snapshot, self.network, increment, self.identity_residual)


_HELPER = None


def _helper():
    """The one helper thread of :class:`Trajectory` (``threads=2``), started on first use."""
    global _HELPER
    if _HELPER is None:
        from concurrent.futures import ThreadPoolExecutor
        _HELPER = ThreadPoolExecutor(max_workers=1, thread_name_prefix="dem-strain-network")
    return _HELPER


def _equal(a, b) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return a is b or np.array_equal(a, b)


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
    ``threads=2``: :meth:`add` builds each frame's network in a second thread while the
    calling thread computes the increment and the stresses, which do not need it (the
    compiled kernels let go of the GIL): the same results to the bit and the same errors in
    the same order (network, increment, stresses), in about the network's time instead of
    the sum. Measured on a 2-core VM: shorter on LAMMPS frames replayed outside LAMMPS, no
    faster inside a LAMMPS callback (:class:`~dem_strain.protocols.insitu.InSituTrajectory`
    keeps one thread by default).

    A Trajectory pickles (with picklable callbacks, or none): what the next increment needs
    is the previous frame's network, so it can live in a worker process and go on there.
    """

    def __init__(self, method: str = "fast",
                 on_frame: Callable[[FrameResult, IncrementResult | None], None] | None = None,
                 *, on_increment: Callable[[Increment, IncrementResult], None] | None = None,
                 keep_contacts: bool = False, progress: bool | None = None,
                 wall_kinematics: str = "box", threads: int = 1):
        if threads not in (1, 2):
            raise ValueError(f"threads must be 1 or 2, not {threads!r}")
        self.threads = threads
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
        if self.threads > 1 and self.previous is not None:
            return self._add_beside_network(snapshot)
        return self.finish(self.begin(snapshot), snapshot)

    def _add_beside_network(self, snapshot: Snapshot
                            ) -> tuple[FrameResult, IncrementResult | None]:
        """:meth:`add` with the network in the helper thread, the increment and
        :func:`measure_frame` here. Errors as :meth:`add` raises them: the network's first,
        then the increment's (the stresses are not computed after it), then the stresses'."""
        previous = self.previous
        network = _helper().submit(ContactNetwork(self.method).compute, snapshot, previous)
        increment = measured = failed = None
        # an error here is raised after the network's own, if any; an interrupt at once
        # (the network the helper thread then finishes is dropped)
        try:
            increment = Increment(previous, self.wall_kinematics).compute(snapshot)
            measured = self.measure(snapshot)
        except Exception as err:
            failed = err
        net = network.result()
        if failed is not None:
            raise failed
        begun = BegunFrame(snapshot, net, increment, identity_residual(net))
        return self.finish(begun, snapshot, measured)

    def begin(self, snapshot: Snapshot) -> "BegunFrame":
        """The part of :meth:`add` that needs only the frame's geometry: its network (and
        identity (25)) and the increment (19), (15) from the previous frame. It reads the
        positions, cell, image flags, walls and which pairs touch through which image,
        never a force, and changes nothing here, so it may run on a snapshot built before
        the forces are known, in another thread (:meth:`LammpsRun.run
        <dem_strain.protocols.runner.LammpsRun.run>` does, while LAMMPS computes them).
        :meth:`finish` completes the frame."""
        previous = self.previous
        # the previous frame's network: its pruning and rotation system, while they hold
        net = ContactNetwork(self.method).compute(snapshot, like=previous)
        increment = None
        if previous is not None:
            increment = Increment(previous, self.wall_kinematics).compute(snapshot)
        return BegunFrame(snapshot, net, increment, identity_residual(net))

    def measure(self, snapshot: Snapshot) -> MeasuredFrame:
        """:func:`measure_frame` of the next frame (the part of :meth:`add` that needs the
        forces and no network); changes nothing here, so it may run in another thread."""
        return measure_frame(snapshot, len(self.result.frames))

    def finish(self, begun: "BegunFrame", snapshot: Snapshot,
               measured: MeasuredFrame | None = None
               ) -> tuple[FrameResult, IncrementResult | None]:
        """:meth:`add` from what :meth:`begin` computed. ``snapshot`` is the complete frame
        (forces too); when ``begun`` was computed on another snapshot, its geometry must be
        the same to the bit (:meth:`BegunFrame.same_geometry`), else the frame is begun
        again on ``snapshot`` (so the result is always that of ``add(snapshot)``).
        ``measured``: :meth:`measure` of ``snapshot`` when already computed (of another
        snapshot: ignored)."""
        if begun.snapshot is not snapshot:
            if not begun.same_geometry(snapshot):
                begun = self.begin(snapshot)
            else:
                begun = begun.rebound(snapshot)
        net, increment = begun.network, begun.increment
        frame = analyze_frame(snapshot, net, len(self.result.frames),
                              identity=begun.identity_residual, measured=measured)
        inc = None
        previous = self.previous
        if increment is not None:
            walled = snapshot.walls is not None
            inc = IncrementResult(
                start=int(previous.snapshot.timestep), end=int(snapshot.timestep),
                displacement_gradient=increment.displacement_gradient,
                boundary_displacement_gradient=increment.boundary_displacement_gradient,
                identity_residual=self.result.frames[-1].identity_residual,
                box_displacement_gradient=(increment.box_displacement_gradient if walled
                                           else None),
                wall_slip=increment.wall_slip if walled else None,
                periodic=bool(snapshot.cell.periodic))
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
           "INCREMENT_COLUMNS", "WALL_INCREMENT_COLUMNS", "compose", "log_strain",
           "shear_angle", "analyze_frame", "measure_frame", "MeasuredFrame", "BegunFrame"]
