"""Micromechanical stress and strain tensors, Kruyt & Rothenburg (1996).

Tension positive, as in the paper. ``f`` is the force on id1 from id2; ``l`` the contact
vector from id1 to id2 (``-(dx, dy)`` of LAMMPS); ``h`` the polygon vector (20).
LAMMPS's pressure tensor is compression positive: sigma = -P.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .errors import InputError
from .network import CONTACT, CORNER, PARTICLE, WALL, WALL_POINT, ContactNetwork
from .snapshot import Cell, Snapshot
from .tensor import Tensor2


def _outer_sum(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """sum_c a_i b_j over rows."""
    return a.T @ b if len(a) else np.zeros((2, 2))  # BLAS: 10x einsum at 10^6 rows


# ---------------------------------------------------------------------------------------------
# Stress
# ---------------------------------------------------------------------------------------------

def stress_internal(snapshot: Snapshot) -> Tensor2:
    """Average stress from contact forces, Kruyt & Rothenburg (1996), eq. (8).

    sigma_ij = (1/S) sum_c f_i^c l_j^c over all particle contacts, plus the wall contacts
    with l from the particle centre to the contact point (eq. (7)). Holds in any state and
    equals the LAMMPS pair virial (sign flipped). Uses the contacts' own branch vectors when
    given (see :meth:`Snapshot.contact_vectors`).
    """
    total = _outer_sum(snapshot.contacts.force, snapshot.contact_vectors())
    w = snapshot.wall_contacts
    if w is not None and len(w):
        total += _outer_sum(w.force, w.point - snapshot.positions[snapshot.wall_indices()])
    return Tensor2(total / snapshot.area)


def stress_boundary(snapshot: Snapshot) -> Tensor2:
    """Average stress from boundary forces, Kruyt & Rothenburg (1996), eq. (4).

    Walls: sigma_ij = (1/S) sum_beta f_i^beta x_j^beta over wall contacts. Periodic cell: the
    boundary is the cell, crossed by the contacts whose image shift n is non-zero, so
    sigma_ij = (1/S) sum_c f_i^c (H n^c)_j. Equals eq. (8) only in static equilibrium; see
    :func:`stress_equilibrium_gap`. A free assembly (no walls, not periodic) has no boundary
    forces: zero.
    """
    if snapshot.cell.periodic:
        total = _outer_sum(snapshot.contacts.force, snapshot.cell.shift(snapshot.contact_shifts()))
    elif snapshot.wall_contacts is not None and len(snapshot.wall_contacts):
        total = _outer_sum(snapshot.wall_contacts.force, snapshot.wall_contacts.point)
    else:
        total = np.zeros((2, 2))
    return Tensor2(total / snapshot.area)


def stress_equilibrium_gap(snapshot: Snapshot) -> Tensor2:
    """Eq. (8) minus eq. (4): -(1/S) sum_p F^p_i X^p_j, zero in static equilibrium.

    F^p is the net contact force on particle p, X^p its position (as given; origin-free since
    the internal forces sum to zero). From eq. (6) without assuming eq. (5).
    """
    net = snapshot.net_forces()
    return Tensor2(-_outer_sum(net, snapshot.positions) / snapshot.area)


# ---------------------------------------------------------------------------------------------
# Geometry of the tessellation
# ---------------------------------------------------------------------------------------------

def identity_tensor(network: ContactNetwork) -> Tensor2:
    """(1/S) sum_c l_i^c h_j^c, which equals delta_ij: Kruyt & Rothenburg (1996), eq. (25)."""
    return Tensor2(_outer_sum(network.branch_vectors, network.polygon_vectors) / network.area)


def identity_residual(network: ContactNetwork) -> float:
    """max_ij |(1/S) sum_c l_i h_j - delta_ij|, eq. (25); round-off for a valid tessellation."""
    return float(np.abs(np.asarray(identity_tensor(network)) - np.eye(2)).max())


# ---------------------------------------------------------------------------------------------
# Displacements between two snapshots, on the reference snapshot's network
# ---------------------------------------------------------------------------------------------

def _unwrapped_pair(ref: Snapshot, cur: Snapshot, rows_ref: np.ndarray):
    """Unwrapped positions of the reference rows at both times, and the image offsets.

    With image flags in both snapshots, X = x + H image. Without, the particle's image at the
    current time is the one nearest its affinely mapped reference position (no particle moves
    more than half a cell, relative to the cell's deformation, between the two snapshots).
    Returns (X0, X1, image0) with X0 = x0 + H0 image0.
    """
    rows_cur = cur.index_of(ref.ids[rows_ref], "reference network particle (missing now)")
    x0 = np.take(ref.positions, rows_ref, axis=0)
    x1 = np.take(cur.positions, rows_cur, axis=0)
    if ref.image is not None and cur.image is not None:
        img0 = ref.image[rows_ref]
        return x0 + ref.cell.shift(img0), x1 + cur.cell.shift(cur.image[rows_cur]), img0
    if not ref.cell.periodic:
        return x0, x1, np.zeros_like(x0, dtype=np.int64)
    s0 = ref.cell.fractional(x0)
    s1 = cur.cell.fractional(x1)
    ds = s1 - s0
    ds -= np.rint(ds)
    return x0, cur.cell.cartesian(s0 + ds), np.zeros((len(x0), 2), np.int64)


def continue_cell(reference: Snapshot, current: Snapshot) -> Snapshot:
    """``current`` with its cell re-expressed to continue the reference cell across box flips.

    LAMMPS flips a tilted box (xy -> xy -+ lx) once the tilt passes half a cell, and rewrites
    image flags so that unwrapped positions stay continuous (measured: tests/test_bad_input.py).
    The lattice of images is unchanged, only its description jumps, so we handle it: xy is
    shifted by the whole cell lengths k lx that make it continuous and image flags are
    re-expressed (ix -> ix - k iy), leaving every unwrapped position as it was. k comes from
    the affine fit of the unwrapped positions when both snapshots have image flags (right for
    any number of flips, and 0 with ``flip no``); without them, a jump of xy by more than lx/2
    between two tilts that are both within half a cell is taken as one flip.
    """
    c0, c1 = reference.cell, current.cell
    if not (c0.periodic and c1.periodic) or (c0.xy == 0.0 and c1.xy == 0.0):
        return current
    lx = c1.lx
    if reference.image is not None and current.image is not None:
        # k needs xy to within lx/2 only: a strided sample of a few thousand particles will do
        r0 = np.arange(0, reference.n_particles, max(1, reference.n_particles // 4096))
        try:
            r1 = current.index_of(reference.ids[r0])
        except InputError:
            return current  # particles missing: Increment.compute names them
        if len(r0) < 3:
            return current
        a = reference.positions[r0] + c0.shift(reference.image[r0])
        b = current.positions[r1] + c1.shift(current.image[r1])
        a = a - a.mean(axis=0)
        b = b - b.mean(axis=0)
        fit, *_ = np.linalg.lstsq(a, b, rcond=None)     # b = a @ F^T
        xy_expected = (fit.T @ c0.matrix)[0, 1]
    else:
        half = 0.5 * lx * (1 + 1e-9)
        if abs(c1.xy - c0.xy) <= 0.5 * lx or abs(c0.xy) > half or abs(c1.xy) > half:
            return current
        xy_expected = c0.xy
    k = int(np.rint((xy_expected - c1.xy) / lx))
    if k == 0:
        return current
    matrix = c1.matrix.copy()
    matrix[0, 1] += k * lx
    image = None
    if current.image is not None:
        image = current.image.copy()
        image[:, 0] -= k * image[:, 1]
    return replace(current, cell=Cell(c1.origin, matrix, periodic=True), image=image,
                   _cache={})


class Increment:
    """Displacement gradient between a reference snapshot (its network) and a current one.

    ``Increment(network).compute(current)`` returns self. Properties:

    * ``relative_displacements``: Delta l^c of every network edge (tail to head);
    * ``displacement_gradient``: eq. (19), (1/S) sum_c Delta l_i^c h_j^c;
    * ``boundary_displacement_gradient``: eq. (15); periodic cell: F1 F0^-1 - I of the cell;
    * ``strain`` (21) and ``rotation``: symmetric and antisymmetric parts of (19);
    * ``non_affine``: Delta l^c - theta l^c, the departure from uniform strain (27).

    Boundary kinematics with walls (our choice, written down): a wall-contact vertex is the
    contact point, and at the current time it is the projection of the same particle's centre
    onto the same wall in its current position: it moves with the wall normally and with the
    particle tangentially. Corners move with the wall box. So (15) = (19) to round-off; the
    box strain differs from them by the particles' tangential slip along the walls.
    """

    def __init__(self, network: ContactNetwork):
        self.network = network
        self._dl = None
        self._theta = None
        self._boundary = None
        self._current = None

    def compute(self, current: Snapshot) -> "Increment":
        net = self.network
        ref = net.snapshot
        g = net.graph
        if ref.cell.periodic != current.cell.periodic or (ref.walls is None) != (current.walls is None):
            raise current.error("reference and current snapshots have different boundaries")
        current = continue_cell(ref, current)  # a LAMMPS box flip is a change of description
        is_particle = g.vertex_kind == PARTICLE
        rows_ref = g.particle[is_particle]
        X0, X1, img0 = _unwrapped_pair(ref, current, rows_ref)
        if len(rows_ref) == g.n_vertices:  # no boundary vertices (periodic cell)
            u = X1
            u -= X0
            vertex_image = img0
        else:
            u = np.zeros((g.n_vertices, 2))
            u[is_particle] = X1 - X0
            vertex_image = np.zeros((g.n_vertices, 2), np.int64)
            vertex_image[is_particle] = img0
        if ref.walls is not None:
            self._wall_kinematics(u, X1, current)
        # Shift relative to the unwrapped reference positions, carried unchanged (DESIGN.md).
        if img0.any():
            shift_unwrapped = g.shift + vertex_image[g.tail] - vertex_image[g.head]
        else:
            shift_unwrapped = g.shift
        dH = current.cell.matrix - ref.cell.matrix
        dl = u[g.head] - u[g.tail]
        if dH.any():
            crossing = np.flatnonzero((shift_unwrapped[:, 0] != 0) | (shift_unwrapped[:, 1] != 0))
            dl[crossing] += shift_unwrapped[crossing] @ dH.T
        self._dl = dl
        self._u = u
        self._theta = Tensor2(_outer_sum(dl, net.polygon_vectors) / net.area)
        self._current = current
        self._boundary = None
        return self

    def _wall_kinematics(self, u: np.ndarray, X1_particles: np.ndarray, current: Snapshot):
        g = self.network.graph
        walls1 = current.walls
        is_particle = g.vertex_kind == PARTICLE
        x1 = np.zeros((g.n_vertices, 2))
        x1[is_particle] = X1_particles
        wall_edges = np.flatnonzero(g.edge_kind == WALL)
        p_vertex, w_vertex = g.tail[wall_edges], g.head[wall_edges]
        x1[w_vertex] = walls1.project(g.wall_of_vertex[w_vertex], x1[p_vertex])
        corners = np.flatnonzero(g.vertex_kind == CORNER)
        x1[corners] = walls1.corners
        moved = (g.vertex_kind == WALL_POINT) | (g.vertex_kind == CORNER)
        u[moved] = x1[moved] - g.positions[moved]

    def _need(self):
        if self._theta is None:
            raise RuntimeError("call compute(current) first")

    @property
    def relative_displacements(self) -> np.ndarray:
        self._need()
        return self._dl

    @property
    def displacement_gradient(self) -> Tensor2:
        """Eq. (19): theta_ij = (1/S) sum_c Delta l_i^c h_j^c, on the reference network."""
        self._need()
        return self._theta

    @property
    def strain(self) -> Tensor2:
        """Eq. (21): symmetric part of (19)."""
        return self.displacement_gradient.symmetric

    @property
    def rotation(self) -> Tensor2:
        return self.displacement_gradient.antisymmetric

    @property
    def boundary_displacement_gradient(self) -> Tensor2:
        """Eq. (15) on the network's boundary; periodic cell: F(t1) F(t0)^-1 - I."""
        self._need()
        if self._boundary is None:
            self._boundary = boundary_displacement_gradient(self.network, self._current,
                                                            self._u)
        return self._boundary

    @property
    def non_affine(self) -> np.ndarray:
        """Delta l^c - theta l^c per edge: departure from uniform strain, eq. (27)."""
        theta = np.asarray(self.displacement_gradient)
        return self._dl - self.network.branch_vectors @ theta.T


def boundary_displacement_gradient(network: ContactNetwork, current: Snapshot,
                                   vertex_displacements: np.ndarray | None = None) -> Tensor2:
    """Average displacement gradient from the boundary, Kruyt & Rothenburg (1996), eq. (15).

    theta_ij = -(1/S) e_jk sum_alpha Delta l_i^alpha x_k^alpha over the boundary sides alpha,
    traversed counter-clockwise, x^alpha the side's midpoint (exact for displacements linear
    along each side). Periodic cell: the cell is the boundary, theta = H1 H0^-1 - I.
    """
    ref = network.snapshot
    if ref.cell.periodic:
        return Tensor2(current.cell.matrix @ np.linalg.inv(ref.cell.matrix) - np.eye(2))
    if vertex_displacements is None:
        vertex_displacements = Increment(network).compute(current)._u
    g = network.graph
    t = network.tessellation
    # Outer-face half-edges run clockwise; their twins are the boundary sides, ccw.
    outer_left = t.left_face == t.outer_face     # edge traversed along l by the outer face
    outer_right = t.right_face == t.outer_face
    u = vertex_displacements
    # A side traversed ccw goes tail->head when the outer face is on its right.
    dl = np.concatenate([(u[g.head] - u[g.tail])[outer_right],
                         (u[g.tail] - u[g.head])[outer_left]])
    mid_all = g.positions[g.tail] + 0.5 * g.edge_vector
    mid = np.concatenate([mid_all[outer_right], mid_all[outer_left]])
    total = np.column_stack([-(dl.T @ mid[:, 1]), dl.T @ mid[:, 0]])
    return Tensor2(total / network.area)


# ---------------------------------------------------------------------------------------------
# Uniform strain and uniform stress
# ---------------------------------------------------------------------------------------------

def uniform_strain_displacements(network: ContactNetwork, gradient) -> np.ndarray:
    """Delta l^c = theta_ij l_j^c: uniform strain, Kruyt & Rothenburg (1996), eq. (27).

    With the full displacement gradient theta, eq. (19) returns theta exactly (by (25)).
    """
    return network.branch_vectors @ np.asarray(gradient).T


def uniform_stress_forces(network: ContactNetwork, stress) -> np.ndarray:
    """f^c = sigma_ij h_j^c: uniform stress, Kruyt & Rothenburg (1996), eq. (28).

    These forces are in equilibrium at every particle (the polygon vectors around a particle
    sum to zero) and eq. (8) returns sigma exactly (by (25)).
    """
    return network.polygon_vectors @ np.asarray(stress).T


def network_contact_forces(network: ContactNetwork) -> np.ndarray:
    """Force on the tail from the head of every network edge (sides carry none), (E, 2)."""
    g = network.graph
    snap = network.snapshot
    f = np.zeros((g.n_edges, 2))
    c = g.edge_kind == CONTACT
    f[c] = snap.contacts.force[g.contact[c]]
    w = g.edge_kind == WALL
    if w.any():
        f[w] = snap.wall_contacts.force[g.contact[w]]
    return f


def non_uniform_forces(network: ContactNetwork) -> np.ndarray:
    """f^c - sigma h^c per edge: departure from uniform stress (28), sigma from eq. (8) on
    the network's own contacts."""
    f = network_contact_forces(network)
    sigma = _outer_sum(f, network.branch_vectors) / network.area
    return f - uniform_stress_forces(network, sigma)


__all__ = [
    "stress_internal", "stress_boundary", "stress_equilibrium_gap", "identity_tensor",
    "identity_residual", "Increment", "boundary_displacement_gradient", "continue_cell",
    "uniform_strain_displacements", "uniform_stress_forces", "network_contact_forces",
    "non_uniform_forces",
]
