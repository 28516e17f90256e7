"""Average displacement gradient of a 2D assembly: the second half of Kruyt & Rothenburg
(1996).

The tessellation identity (25), the displacement gradient (19) from relative displacements
and polygon vectors, its boundary form (15), strain (21) and uniform strain (27). ``l`` is the
contact vector from id1 to id2, ``h`` the polygon vector (20). A LAMMPS box flip between two
snapshots is a change of the cell's description only (:func:`dem_strain.snapshot.continue_cell`).
"""

from __future__ import annotations

import numpy as np

from . import kernel
from .boundary import boundary_displacements, check_kinematics
from .computed import computed
from .network import PARTICLE, ContactNetwork
from .snapshot import Snapshot, continue_cell
from .tensor2 import Tensor2, outer_sum


def identity_tensor(network: ContactNetwork) -> Tensor2:
    """(1/S) sum_c l_i^c h_j^c, which equals delta_ij: Kruyt & Rothenburg (1996), eq. (25)."""
    return Tensor2(outer_sum(network.branch_vectors, network.polygon_vectors) / network.area)


def identity_residual(network: ContactNetwork) -> float:
    """max_ij |(1/S) sum_c l_i h_j - delta_ij|, eq. (25); round-off for a valid tessellation."""
    return float(np.abs(np.asarray(identity_tensor(network)) - np.eye(2)).max())


def _rows_now(ref: Snapshot, cur: Snapshot, rows_ref: np.ndarray) -> np.ndarray:
    """Rows in ``cur`` of the particles at ``rows_ref`` in ``ref``. Where both snapshots
    list the same ids in the same order (a dump sorted the same way each frame, frames taken
    in situ) they are ``rows_ref`` themselves: two arrays compared in order, instead of a
    lookup of each id in no order."""
    if len(ref.ids) == len(cur.ids) and kernel.equal_integers(ref.ids, cur.ids):
        return rows_ref
    return cur.index_of(np.take(ref.ids, rows_ref),
                        missing="of the reference frame's network is missing from this frame")


def _unwrapped_pair(ref: Snapshot, cur: Snapshot, rows_ref: np.ndarray):
    """Unwrapped positions of the reference rows at both times, and the image offsets.

    With image flags in both snapshots, X = x + H image. Without, the particle's image at the
    current time is the one nearest its affinely mapped reference position (no particle moves
    more than half a cell, relative to the cell's deformation, between the two snapshots).
    Returns (X0, X1, image0) with X0 = x0 + H0 image0.
    """
    rows_cur = _rows_now(ref, cur, rows_ref)
    # np.take along axis 0: row gathers several times faster than fancy indexing
    x0 = np.take(ref.positions, rows_ref, axis=0)
    x1 = np.take(cur.positions, rows_cur, axis=0)
    if ref.image is not None and cur.image is not None:
        img0 = np.take(ref.image, rows_ref, axis=0)
        x0 += ref.cell.shift(img0)
        x1 += cur.cell.shift(np.take(cur.image, rows_cur, axis=0))
        return x0, x1, img0
    if not ref.cell.periodic:
        return x0, x1, np.zeros_like(x0, dtype=np.int64)
    s0 = ref.cell.fractional(x0)
    ds = cur.cell.fractional(x1)
    del x1
    ds -= s0                  # in place: (N, 2) temporaries cost memory at 10^6 disks
    ds -= np.rint(ds)
    s0 += ds
    return x0, cur.cell.cartesian(s0), np.zeros((len(x0), 2), np.int64)


def _periodic_displacements(ref: Snapshot, cur: Snapshot, rows_ref: np.ndarray):
    """The displacements X1 - X0 of :func:`_unwrapped_pair` on a periodic cell without
    image flags, in one pass of the compiled kernel (the same operations, the same
    numbers); None where that function takes another route or there is no kernel."""
    compiled = kernel.get()
    if compiled is None or not ref.cell.periodic or (ref.image is not None
                                                     and cur.image is not None):
        return None
    rows_cur = _rows_now(ref, cur, rows_ref)
    u = np.empty((len(rows_ref), 2))
    compiled.periodic_displacements(
        np.ascontiguousarray(ref.positions, np.float64), np.ascontiguousarray(rows_ref, np.int64),
        ref.cell.origin, np.ascontiguousarray(ref.cell.inverse),
        np.ascontiguousarray(cur.positions, np.float64), np.ascontiguousarray(rows_cur, np.int64),
        cur.cell.origin, np.ascontiguousarray(cur.cell.inverse),
        np.ascontiguousarray(cur.cell.matrix), u)
    return u


def _unwrapped_displacements(ref: Snapshot, cur: Snapshot, rows_ref: np.ndarray):
    """The displacements X1 - X0 of :func:`_unwrapped_pair` on a periodic cell with image
    flags in both snapshots, in one pass of the compiled kernel (the same operations, the
    same numbers), and whether any reference image flag is non-zero; None where that
    function takes another route or there is no kernel."""
    compiled = kernel.get()
    if compiled is None or not ref.cell.periodic or ref.image is None or cur.image is None:
        return None
    rows_cur = _rows_now(ref, cur, rows_ref)
    u = np.empty((len(rows_ref), 2))
    any_image = compiled.unwrapped_displacements(
        np.ascontiguousarray(ref.positions, np.float64), np.ascontiguousarray(ref.image, np.int64),
        np.ascontiguousarray(ref.cell.matrix), np.ascontiguousarray(rows_ref, np.int64),
        np.ascontiguousarray(cur.positions, np.float64), np.ascontiguousarray(cur.image, np.int64),
        np.ascontiguousarray(cur.cell.matrix), np.ascontiguousarray(rows_cur, np.int64), u)
    return u, any_image


class Increment:
    """Displacement gradient between a reference snapshot (its network) and a current one.

    ``Increment(network).compute(current)`` returns self. Properties:

    * ``relative_displacements``: Delta l^c of every network edge (tail to head);
    * ``displacement_gradient``: eq. (19), (1/S) sum_c Delta l_i^c h_j^c;
    * ``boundary_displacement_gradient``: eq. (15); periodic cell: F1 F0^-1 - I of the cell;
    * ``strain`` (21) and ``rotation``: symmetric and antisymmetric parts of (19);
    * ``non_affine``: Delta l^c - theta l^c, the departure from uniform strain (27).

    Walls: ``wall_kinematics`` says how the boundary vertices (wall-contact points and
    corners) move (:mod:`dem_strain.boundary`). ``"box"`` (default): with the wall box,
    affinely, so (19) = (15) = the box's diag(B1/B0 - 1, H1/H0 - 1) to round-off, the
    paper's box test (29). ``"particle"``: a wall-contact point follows its particle along
    the wall. ``wall_slip`` is the difference of the two, (19) under ``"particle"`` minus
    (19) under ``"box"``: the particles' tangential slip along the walls.
    """

    def __init__(self, network: ContactNetwork, wall_kinematics: str = "box"):
        self.network = network
        self.wall_kinematics = check_kinematics(wall_kinematics)
        self._slip = None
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
        all_particles = bool(is_particle.all())
        rows_ref = g.particle if all_particles else g.particle[is_particle]
        # no boundary vertices (periodic cell): the kernel's one pass, where it applies
        u = _periodic_displacements(ref, current, rows_ref) if all_particles else None
        unwrapped = (_unwrapped_displacements(ref, current, rows_ref)
                     if u is None and all_particles else None)
        if u is not None:
            img0 = vertex_image = None  # no image flags: every edge keeps its shift
        elif unwrapped is not None:
            u, any_image = unwrapped
            # all image flags zero: every edge keeps its shift, as without them
            img0 = vertex_image = (np.take(ref.image, rows_ref, axis=0) if any_image
                                   else None)
        elif len(rows_ref) == g.n_vertices:
            X0, X1, img0 = _unwrapped_pair(ref, current, rows_ref)
            u = X1
            u -= X0
            vertex_image = img0
        else:
            X0, X1, img0 = _unwrapped_pair(ref, current, rows_ref)
            u = np.zeros((g.n_vertices, 2))
            u[is_particle] = X1 - X0
            vertex_image = np.zeros((g.n_vertices, 2), np.int64)
            vertex_image[is_particle] = img0
        if ref.walls is not None:
            moved, du = boundary_displacements(g, ref.walls, current.walls, X1,
                                               self.wall_kinematics)
            u[moved] = du
            self._X1 = X1
        # Each edge keeps its reference image shift, re-expressed for the unwrapped reference
        # positions: the network (and which image a contact sees) is the reference's.
        if img0 is not None and img0.any():
            shift_unwrapped = np.take(vertex_image, g.tail, axis=0)
            shift_unwrapped -= np.take(vertex_image, g.head, axis=0)
            shift_unwrapped += g.shift
        else:
            shift_unwrapped = g.shift
        dH = current.cell.matrix - ref.cell.matrix
        compiled = kernel.get()
        if compiled is not None and g.n_vertices < 2 ** 31 - 1:
            dl = np.empty((g.n_edges, 2))
            compiled.edge_differences(u, np.ascontiguousarray(g.tail, np.int32),
                                      np.ascontiguousarray(g.head, np.int32), dl)
        else:
            dl = np.take(u, g.head, axis=0)  # u[head] - u[tail], one temporary, not two
            dl -= np.take(u, g.tail, axis=0)
        if dH.any():
            if compiled is not None:  # the same rows, one pass
                if not (shift_unwrapped.dtype in (np.int32, np.int64)
                        and shift_unwrapped.flags.c_contiguous):
                    shift_unwrapped = np.ascontiguousarray(shift_unwrapped, np.int64)
                crossing = np.empty(len(shift_unwrapped), np.int64)
                crossing = crossing[:compiled.nonzero_rows(shift_unwrapped, crossing)]
            else:
                crossing = np.flatnonzero((shift_unwrapped[:, 0] != 0)
                                          | (shift_unwrapped[:, 1] != 0))
            dl[crossing] += np.take(shift_unwrapped, crossing, axis=0) @ dH.T
        self._dl = dl
        self._u = u
        self._theta = Tensor2(outer_sum(dl, net.polygon_vectors) / net.area)
        self._current = current
        self._boundary = None
        self._slip = None
        return self

    def _rebind(self, old: Snapshot, new: Snapshot) -> None:
        """Hold ``new`` as the current snapshot instead of ``old``, its twin of the same
        geometry to the bit (``BegunFrame.same_geometry`` checks): every number stays."""
        self._current = new if self._current is old else continue_cell(self.network.snapshot, new)

    @computed("_theta", "current")
    def relative_displacements(self) -> np.ndarray:
        return self._dl

    @computed("_theta", "current")
    def displacement_gradient(self) -> Tensor2:
        """Eq. (19): theta_ij = (1/S) sum_c Delta l_i^c h_j^c, on the reference network."""
        return self._theta

    @property
    def strain(self) -> Tensor2:
        """Eq. (21): symmetric part of (19)."""
        return self.displacement_gradient.symmetric

    @property
    def rotation(self) -> Tensor2:
        return self.displacement_gradient.antisymmetric

    @computed("_theta", "current")
    def boundary_displacement_gradient(self) -> Tensor2:
        """Eq. (15) on the network's boundary; periodic cell: F(t1) F(t0)^-1 - I."""
        if self._boundary is None:
            self._boundary = boundary_displacement_gradient(self.network, self._current,
                                                            self._u)
        return self._boundary

    @computed("_theta", "current")
    def box_displacement_gradient(self) -> Tensor2:
        """The boundary's own gradient: cell H1 H0^-1 - I, or the wall box's
        diag(B1/B0 - 1, H1/H0 - 1) (Kruyt & Rothenburg (1996), eq. (29) per increment);
        None for a free assembly."""
        ref, cur = self.network.snapshot, self._current
        if ref.walls is not None:
            return Tensor2(np.diag(ref.walls.stretch_to(cur.walls)))
        if ref.cell.periodic:
            return Tensor2(cur.cell.matrix @ ref.cell.inverse - np.eye(2))
        return None

    @computed("_theta", "current")
    def wall_slip(self) -> Tensor2 | None:
        """Walls: (19) with wall-contact points that follow their particles along the walls
        minus (19) with the box kinematics: the particles' tangential slip along the walls
        relative to the walls' affine motion (zero on the diagonal per increment). None
        without walls."""
        if self.network.snapshot.walls is None:
            return None
        if self._slip is None:
            # only the boundary vertices move differently: (19) is linear in Delta l
            g, ref = self.network.graph, self.network.snapshot
            moved, du_particle = boundary_displacements(g, ref.walls, self._current.walls,
                                                        self._X1, "particle")
            _, du_box = boundary_displacements(g, ref.walls, self._current.walls, self._X1,
                                               "box")
            du = np.zeros((g.n_vertices, 2))
            du[moved] = du_particle - du_box
            self._slip = Tensor2(outer_sum(du[g.head] - du[g.tail],
                                            self.network.polygon_vectors) / self.network.area)
        return self._slip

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
        return Tensor2(current.cell.matrix @ ref.cell.inverse - np.eye(2))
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


def uniform_strain_displacements(network: ContactNetwork, gradient) -> np.ndarray:
    """Delta l^c = theta_ij l_j^c: uniform strain, Kruyt & Rothenburg (1996), eq. (27).

    With the full displacement gradient theta, eq. (19) returns theta exactly (by (25)).
    """
    return network.branch_vectors @ np.asarray(gradient).T


__all__ = ["identity_tensor", "identity_residual", "Increment",
           "boundary_displacement_gradient", "uniform_strain_displacements"]
