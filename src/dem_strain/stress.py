"""Average stress of a 2D assembly: the first half of Kruyt & Rothenburg (1996).

The boundary form (4), the contact form (8), their difference (zero in static equilibrium)
and uniform stress (28). Tension positive, as in the paper. ``f`` is the force on id1 from
id2; ``l`` the contact vector from id1 to id2 (``-(dx, dy)`` of LAMMPS). LAMMPS's pressure
tensor is compression positive: sigma = -P.
"""

from __future__ import annotations

import numpy as np

from . import kernel
from .network import CONTACT, WALL, ContactNetwork
from .snapshot import Snapshot
from .tensor2 import Tensor2, outer_sum


def contact_sums(snapshot: Snapshot) -> np.ndarray | None:
    """The sums over the particle contacts behind (8), (4) and the orientation statistics,
    in one pass of the compiled kernel (cached on the snapshot); None without the kernel
    or the contacts. out[0:4]: sum f_i l_j (8); out[4:8]: sum f_i (H n)_j (4), periodic;
    out[8:14]: M, sum c, sum s, sum c c, sum c s, sum s s with c = cos 2 phi, s = sin 2 phi
    of l; out[14:20]: sum fn, sum c fn, sum s fn, sum ft, sum c ft, sum s ft, with
    fn = -f.n, ft = f.t (see :func:`dem_strain.trajectory.analyze_frame`)."""
    compiled = kernel.get()
    if compiled is None or snapshot.n_contacts == 0:
        return None
    cached = snapshot._cache.get("contact_sums")
    if cached is None:
        c = snapshot.contacts
        if c.branch is not None:  # l = -branch, as contact_vectors()
            l, sign = c.branch, -1.0
        else:
            l, sign = snapshot.branch_vectors(), 1.0
        shift = snapshot.contact_shifts() if snapshot.cell.periodic else np.zeros((0, 2), np.int64)
        cached = np.empty(20)
        compiled.contact_sums(np.ascontiguousarray(c.force, np.float64),
                              np.ascontiguousarray(l, np.float64), sign,
                              np.ascontiguousarray(shift, np.int64),
                              np.ascontiguousarray(snapshot.cell.matrix), cached)
        cached.setflags(write=False)
        snapshot._cache["contact_sums"] = cached
    return cached


def stress_internal(snapshot: Snapshot, area: float | None = None) -> Tensor2:
    """Average stress from contact forces, Kruyt & Rothenburg (1996), eq. (8).

    sigma_ij = (1/S) sum_c f_i^c l_j^c over all particle contacts, plus the wall contacts
    with l from the particle centre to the contact point (eq. (7)). Holds in any state and
    equals the LAMMPS pair virial (sign flipped). Uses the contacts' own branch vectors when
    given (see :meth:`Snapshot.contact_vectors`). S: ``area``, else :attr:`Snapshot.area`
    (the cell or the wall box). A free assembly (neither periodic nor walled) has no box of
    its own, the dump's box being any size: pass its network's area
    (:attr:`~dem_strain.network.ContactNetwork.area`, inside the boundary polygon, the S of
    the strain (19)), as :func:`dem_strain.trajectory.analyze_frame` does.
    """
    sums = contact_sums(snapshot)
    c = snapshot.contacts
    if sums is not None:
        total = sums[0:4].reshape(2, 2).copy()
    else:
        # l = -branch when the contacts carry it: negate the 2x2 sum, not the (M, 2) rows
        total = (-outer_sum(c.force, c.branch) if c.branch is not None
                 else outer_sum(c.force, snapshot.contact_vectors()))
    w = snapshot.wall_contacts
    if w is not None and len(w):
        total += outer_sum(w.force, w.point - snapshot.positions[snapshot.wall_indices()])
    return Tensor2(total / (snapshot.area if area is None else area))


def stress_boundary(snapshot: Snapshot, area: float | None = None) -> Tensor2:
    """Average stress from boundary forces, Kruyt & Rothenburg (1996), eq. (4).

    Walls: sigma_ij = (1/S) sum_beta f_i^beta x_j^beta over wall contacts. Periodic cell: the
    boundary is the cell, crossed by the contacts whose image shift n is non-zero, so
    sigma_ij = (1/S) sum_c f_i^c (H n^c)_j. Equals eq. (8) only in static equilibrium; see
    :func:`stress_equilibrium_gap`. A free assembly (no walls, not periodic) has no boundary
    forces: zero. S: ``area``, else :attr:`Snapshot.area`, as :func:`stress_internal`.
    """
    if snapshot.cell.periodic:
        sums = contact_sums(snapshot)
        if sums is not None:
            total = sums[4:8].reshape(2, 2).copy()
        else:
            # sum_c f_i (H n)_j = (sum_c f_i n_k) H_jk: one product with the integer shifts
            total = outer_sum(snapshot.contacts.force,
                              snapshot.contact_shifts().astype(float)) @ snapshot.cell.matrix.T
    elif snapshot.wall_contacts is not None and len(snapshot.wall_contacts):
        total = outer_sum(snapshot.wall_contacts.force, snapshot.wall_contacts.point)
    else:
        total = np.zeros((2, 2))
    return Tensor2(total / (snapshot.area if area is None else area))


def stress_equilibrium_gap(snapshot: Snapshot, area: float | None = None) -> Tensor2:
    """Eq. (8) minus eq. (4): -(1/S) sum_p F^p_i X^p_j, zero in static equilibrium.

    F^p is the net contact force on particle p, X^p its position (as given; origin-free since
    the internal forces sum to zero). From eq. (6) without assuming eq. (5). S: ``area``,
    else :attr:`Snapshot.area`, as :func:`stress_internal`.
    """
    net = snapshot.net_forces()
    return Tensor2(-outer_sum(net, snapshot.positions) / (snapshot.area if area is None else area))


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
    sigma = outer_sum(f, network.branch_vectors) / network.area
    return f - uniform_stress_forces(network, sigma)


__all__ = ["contact_sums", "stress_internal", "stress_boundary", "stress_equilibrium_gap",
           "uniform_stress_forces", "network_contact_forces", "non_uniform_forces"]
