"""Synthetic contact networks with known answers: regular lattices and random Delaunay networks.

Used by the tests and available to users' own test suites. Each function returns a
:class:`~dem_strain.snapshot.Snapshot` whose contacts carry zero force and branch vectors
``x(id1) - x(id2)`` of the interacting image.
"""

from __future__ import annotations

import numpy as np

from .snapshot import Cell, Contacts, Snapshot

# Unit cells: (cell vectors as columns, basis points in fractional coords, bonds as
# (basis i, basis j, cell offset of j)).
_UNIT_CELLS = {
    "square": (np.eye(2), [(0.0, 0.0)],
               [(0, 0, (1, 0)), (0, 0, (0, 1))]),
    "triangular": (np.array([[1.0, 0.5], [0.0, np.sqrt(3) / 2]]), [(0.0, 0.0)],
                   [(0, 0, (1, 0)), (0, 0, (0, 1)), (0, 0, (-1, 1))]),
    "honeycomb": (np.array([[np.sqrt(3), np.sqrt(3) / 2], [0.0, 1.5]]),
                  [(0.0, 0.0), (1 / 3, 1 / 3)],
                  [(0, 1, (0, 0)), (1, 0, (1, 0)), (1, 0, (0, 1))]),
    "kagome": (np.array([[2.0, 1.0], [0.0, np.sqrt(3)]]),
               [(0.0, 0.0), (0.5, 0.0), (0.0, 0.5)],
               [(0, 1, (0, 0)), (0, 2, (0, 0)), (1, 2, (0, 0)),
                (1, 0, (1, 0)), (2, 0, (0, 1)), (1, 2, (1, -1))]),
}

LATTICES = tuple(_UNIT_CELLS)

# Faces per unit cell of each lattice (for Euler checks in tests).
FACES_PER_CELL = {"square": 1, "triangular": 2, "honeycomb": 1, "kagome": 3}


def lattice(kind: str, nx: int, ny: int, spacing: float = 1.0, tilt: float = 0.0,
            origin=(0.0, 0.0)) -> Snapshot:
    """A periodic ``kind`` lattice of nx by ny unit cells (one vertex per lattice site).

    ``tilt`` adds a multiple of the cell's y vector's x-shift (a triclinic cell that holds
    the same lattice, sheared by whole lattice rows, i.e. the same network).
    """
    vectors, basis, bonds = _UNIT_CELLS[kind]
    a = vectors[:, 0] * spacing
    b = vectors[:, 1] * spacing
    nb = len(basis)
    ids, pos = [], []
    index = {}
    for j in range(ny):
        for i in range(nx):
            for k, (s, t) in enumerate(basis):
                index[(i, j, k)] = len(pos)
                pos.append(origin + (i + s) * a + (j + t) * b)
    pos = np.array(pos)
    matrix = np.column_stack([nx * a, ny * b])
    cell = Cell(origin=origin, matrix=matrix, periodic=True)
    id1, id2, branch = [], [], []
    for j in range(ny):
        for i in range(nx):
            for (k1, k2, (di, dj)) in bonds:
                p = index[(i, j, k1)]
                q = index[((i + di) % nx, (j + dj) % ny, k2)]
                l = (i + di + basis[k2][0] - i - basis[k1][0]) * a + \
                    (j + dj + basis[k2][1] - j - basis[k1][1]) * b
                id1.append(p + 1)
                id2.append(q + 1)
                branch.append(-l)
    snap = Snapshot(cell=cell, ids=np.arange(1, len(pos) + 1), positions=pos,
                    contacts=Contacts(id1, id2, np.zeros((len(id1), 2)), np.array(branch)),
                    radii=np.full(len(pos), 0.5 * spacing))
    if tilt:
        snap = retilt(snap, tilt)
    del nb
    return snap.validated()


def retilt(snapshot: Snapshot, xy: float) -> Snapshot:
    """The same points and contacts described in a cell with tilt ``xy`` (same lattice)."""
    m = snapshot.cell.matrix.copy()
    m[0, 1] = xy
    cell = Cell(origin=snapshot.cell.origin, matrix=m, periodic=True)
    return Snapshot(cell=cell, ids=snapshot.ids, positions=snapshot.positions,
                    contacts=snapshot.contacts, radii=snapshot.radii).validated()


def periodic_delaunay(positions: np.ndarray, cell: Cell) -> Contacts:
    """Contacts of the periodic Delaunay triangulation of ``positions`` in ``cell``.

    Triangulates the 3x3 periodic cover and keeps each torus edge once, with its image.
    """
    pos = np.asarray(positions, dtype=float)
    n = len(pos)
    offsets = np.array([(i, j) for j in (-1, 0, 1) for i in (-1, 0, 1)])
    cover = (pos[None, :, :] + cell.shift(offsets)[:, None, :]).reshape(-1, 2)
    owner = np.tile(np.arange(n), len(offsets))
    image = np.repeat(offsets, n, axis=0)
    from scipy.spatial import Delaunay  # only the random networks need scipy
    s = Delaunay(cover).simplices
    edges = np.concatenate([s[:, [0, 1]], s[:, [1, 2]], s[:, [2, 0]]])
    edges = edges[(image[edges[:, 0]] == 0).all(axis=1)]
    p, q = owner[edges[:, 0]], owner[edges[:, 1]]
    shift = image[edges[:, 1]]
    # Each torus edge appears twice (once from each end in the central cell): keep p<q, or
    # p==q with a lexicographically positive shift.
    keep = (p < q) | ((p == q) & ((shift[:, 0] > 0) | ((shift[:, 0] == 0) & (shift[:, 1] > 0))))
    key = np.unique(np.column_stack([p, q, shift])[keep], axis=0)
    p, q, shift = key[:, 0], key[:, 1], key[:, 2:]
    l = pos[q] + cell.shift(shift) - pos[p]
    return Contacts(p + 1, q + 1, np.zeros((len(p), 2)), -l)


def random_periodic_network(n: int, seed: int = 0, cell=None) -> Snapshot:
    """Periodic Delaunay network of ``n`` random points in ``cell`` (default: area n square)."""
    rng = np.random.default_rng(seed)
    if cell is None:
        side = np.sqrt(float(n))
        cell = Cell(origin=(0.0, 0.0), matrix=((side, 0.0), (0.0, side)), periodic=True)
    pos = cell.cartesian(rng.random((n, 2)))
    return Snapshot(cell=cell, ids=np.arange(1, n + 1), positions=pos,
                    contacts=periodic_delaunay(pos, cell)).validated()


def random_planar_network(n: int, seed: int = 0, size: float | None = None) -> Snapshot:
    """Delaunay network of ``n`` random points in a square, non-periodic (free boundary)."""
    rng = np.random.default_rng(seed)
    size = np.sqrt(float(n)) if size is None else size
    pos = rng.random((n, 2)) * size
    from scipy.spatial import Delaunay
    tri = Delaunay(pos)
    s = tri.simplices
    edges = np.concatenate([s[:, [0, 1]], s[:, [1, 2]], s[:, [2, 0]]])
    edges = np.unique(np.sort(edges, axis=1), axis=0)
    p, q = edges[:, 0], edges[:, 1]
    cell = Cell(origin=(0.0, 0.0), matrix=((size, 0.0), (0.0, size)), periodic=False)
    return Snapshot(cell=cell, ids=np.arange(1, n + 1), positions=pos,
                    contacts=Contacts(p + 1, q + 1, np.zeros((len(p), 2)),
                                      pos[p] - pos[q])).validated()


def walled_lattice(n: int, jitter: float = 0.0, seed: int = 0, spacing: float = 1.0) -> Snapshot:
    """An n x n square lattice of disks between four walls, each boundary disk touching its
    wall(s); ``jitter`` moves the particles randomly (a fraction of the spacing, < 0.2 keeps
    the network planar). Wall contact points are the projections of the centres on the walls.
    """
    from .snapshot import WallBox, WallContacts
    rng = np.random.default_rng(seed)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="xy")
    pos = (np.column_stack([i.ravel(), j.ravel()]) + 0.5) * spacing
    pos = pos + jitter * spacing * rng.uniform(-1, 1, pos.shape)
    idx = np.arange(n * n).reshape(n, n)
    p = np.concatenate([idx[:, :-1].ravel(), idx[:-1, :].ravel()])
    q = np.concatenate([idx[:, 1:].ravel(), idx[1:, :].ravel()])
    walls = WallBox(0.0, n * spacing, 0.0, n * spacing)
    wall_particle, wall_index = [], []
    for w, rows in ((0, idx[:, 0]), (1, idx[:, -1]), (2, idx[0, :]), (3, idx[-1, :])):
        wall_particle.append(rows)
        wall_index.append(np.full(len(rows), w))
    wall_particle = np.concatenate(wall_particle)
    points = walls.project(np.concatenate(wall_index), pos[wall_particle])
    cell = Cell(origin=(0.0, 0.0), matrix=((n * spacing, 0.0), (0.0, n * spacing)),
                periodic=False)
    return Snapshot(cell=cell, ids=np.arange(1, n * n + 1), positions=pos,
                    contacts=Contacts(p + 1, q + 1, np.zeros((len(p), 2)), pos[p] - pos[q]),
                    radii=np.full(n * n, 0.5 * spacing), walls=walls,
                    wall_contacts=WallContacts(wall_particle + 1, points,
                                               np.zeros((len(points), 2)))).validated()
