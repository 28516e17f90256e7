"""The contact graph that gets tessellated: load-bearing particles, contacts, boundary.

From a :class:`~dem_strain.snapshot.Snapshot` this module

1. drops rattlers and dangling chains repeatedly (vertices with fewer than two contacts carry
   no load and close no polygon), and particles in clusters not connected to the main
   network, and counts all of them;
2. lays out the vertices and edges the tessellation needs:

   * periodic cell: vertices are particles; an edge per contact with its image shift n, so
     that ``l = x_head - x_tail + H n`` (the paper's contact vector l^c, tail = id1);
   * walls: particles plus *boundary vertices*, one per wall contact (the contact point on the
     wall) and the four corners of the wall box; edges are the contacts, one particle-to-wall
     edge per wall contact, and the boundary sides between consecutive boundary vertices
     along each wall;
   * a free assembly (non-periodic, no walls): particles and contacts; the outer face of the
     network is the boundary.

Vectorised numpy only (scipy's connected components only when floating clusters are looked
for): it is shared by the fast path and the reference path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import kernel
from ..errors import NetworkError
from ..snapshot import Snapshot

# Edge kinds
CONTACT, WALL, SIDE = 0, 1, 2
# Vertex kinds
PARTICLE, WALL_POINT, CORNER = 0, 1, 2


@dataclass(frozen=True)
class Pruning:
    """Which particles carry load; counts of those dropped, by reason."""

    kept: np.ndarray            # bool (N,): particle is a vertex of the network
    n_rattlers: int             # no contact at all
    n_dangling: int             # removed by repeated pruning of vertices of degree < 2
    n_floating: int             # in a cluster not connected to the main network

    @property
    def n_removed(self) -> int:
        return self.n_rattlers + self.n_dangling + self.n_floating


@dataclass(frozen=True)
class NetworkGraph:
    """Vertices and edges of the contact network, ready for tessellation.

    ``edge_vector[e]`` is ``l`` from ``tail[e]`` to ``head[e]``; ``shift[e]`` its image shift
    relative to the snapshot's positions (zero off the torus). ``particle[v]`` is the snapshot
    row of vertex ``v`` (-1 for boundary vertices); ``contact[e]`` the snapshot contact row
    (CONTACT edges) or wall-contact row (WALL edges), -1 for sides. ``tail``, ``head``,
    ``shift`` and ``contact`` are int32 where they fit (always, but for absurd inputs),
    else int64.
    """

    positions: np.ndarray
    vertex_kind: np.ndarray
    particle: np.ndarray
    wall_of_vertex: np.ndarray  # wall index of WALL_POINT vertices, -1 otherwise
    tail: np.ndarray
    head: np.ndarray
    edge_vector: np.ndarray
    shift: np.ndarray
    edge_kind: np.ndarray
    contact: np.ndarray
    periodic: bool
    cell_matrix: np.ndarray
    pruning: Pruning

    @property
    def n_vertices(self) -> int:
        return len(self.positions)

    @property
    def n_edges(self) -> int:
        return len(self.tail)


def prune(snapshot: Snapshot, floating: bool = True) -> Pruning:
    """Drop rattlers, dangling chains (repeatedly) and floating clusters; count each.

    Wall contacts count towards a particle's degree (the wall is a vertex that is never
    dropped). The main network is the largest connected component; with walls, the one
    touching the walls. ``floating=False`` skips the connected components (the fast path
    asks for them only when the tessellation shows more than one component).
    """
    n = snapshot.n_particles
    i1, i2 = snapshot.contact_indices()
    wall_rows = snapshot.wall_indices()
    compiled = kernel.get()
    if compiled is not None and max(n, 2 * len(i1) + len(wall_rows)) < 2 ** 31 - 1:
        # all of the below in one call (the same sets): the 2-core by a queue of leaves,
        # the floating clusters by union-find in the same pass over the contacts
        alive = np.empty(n, bool)
        n_rattlers, n_dangling, n_floating = compiled.prune_contacts(
            np.ascontiguousarray(i1, np.int64), np.ascontiguousarray(i2, np.int64),
            np.ascontiguousarray(wall_rows, np.int64), bool(floating), alive,
            np.empty(len(i1), bool))
        return Pruning(kept=alive, n_rattlers=n_rattlers, n_dangling=n_dangling,
                       n_floating=n_floating)
    degree = (np.bincount(i1, minlength=n) + np.bincount(i2, minlength=n)
              + np.bincount(wall_rows, minlength=n))
    rattler = degree == 0
    n_rattlers = int(rattler.sum())
    alive = ~rattler
    edge_alive = np.ones(len(i1), bool)
    wall_alive = np.ones(len(wall_rows), bool)
    # Each pass removes the current leaves; a chain of length L needs L passes. Degrees are
    # updated from the edges that die (few), not recounted.
    while True:
        leaves = np.flatnonzero(alive & (degree < 2))
        if not len(leaves):
            break
        alive[leaves] = False
        dead = np.flatnonzero(edge_alive & ~(alive[i1] & alive[i2]))
        edge_alive[dead] = False
        np.subtract.at(degree, i1[dead], 1)
        np.subtract.at(degree, i2[dead], 1)
        if len(wall_rows):
            dead_w = np.flatnonzero(wall_alive & ~alive[wall_rows])
            wall_alive[dead_w] = False
            np.subtract.at(degree, wall_rows[dead_w], 1)
    n_dangling = int(np.count_nonzero(~rattler & ~alive))

    # Floating clusters: connected components other than the main one.
    in_floating = np.zeros(n, bool)
    if floating and alive.any():
        wall_node = n  # all walls as one extra node, so walled networks stay one component
        label = _components(i1, i2, edge_alive, wall_rows, wall_alive, wall_node)
        if wall_alive.any():
            main = label[wall_node]
        else:
            counts = np.bincount(label[:n][alive])
            main = int(np.argmax(counts))
        in_floating = alive & (label[:n] != main)
        alive &= ~in_floating
    return Pruning(kept=alive, n_rattlers=int(n_rattlers), n_dangling=int(n_dangling),
                   n_floating=int(in_floating.sum()))


def _components(i1, i2, edge_alive, wall_rows, wall_alive, wall_node) -> np.ndarray:
    """Connected-component label of every row and of the wall node (``wall_node`` + 1
    nodes), numbered in order of each component's smallest node (scipy's connected
    components; the kernel's prune_contacts finds them itself)."""
    n = wall_node + 1
    from scipy.sparse.csgraph import connected_components  # ~0.2 s to import: on demand
    all_edges = edge_alive.all()
    rows = np.concatenate([i1 if all_edges else i1[edge_alive], wall_rows[wall_alive]])
    cols = np.concatenate([i2 if all_edges else i2[edge_alive],
                           np.full(wall_alive.sum(), wall_node)])
    _, label = connected_components(_adjacency(rows, cols, n), directed=False)
    return label


def floating_vertices(graph: "NetworkGraph") -> np.ndarray:
    """Particle vertices outside the main connected component of ``graph`` (bool mask over
    vertices), with the same rule as :func:`prune`: the component of the walls' boundary,
    else the one with the most particles."""
    from scipy.sparse.csgraph import connected_components  # ~0.2 s to import: on demand
    n = graph.n_vertices
    _, label = connected_components(_adjacency(graph.tail, graph.head, n), directed=False)
    is_particle = graph.vertex_kind == PARTICLE
    boundary = np.flatnonzero(~is_particle)
    if len(boundary):
        main = label[boundary[0]]  # the sides join all boundary vertices into one ring
    else:
        main = int(np.argmax(np.bincount(label[is_particle])))
    return is_particle & (label != main)


def drop_vertices(graph: "NetworkGraph", drop: np.ndarray) -> tuple["NetworkGraph", np.ndarray]:
    """``graph`` without the vertices ``drop`` (bool mask) and their edges, which must be
    whole components; the dropped particles count as floating. Returns the new graph and
    the mask of edges kept. Orders are kept, so the result equals the graph built from a
    pruning that had dropped them."""
    keep_v = ~drop
    keep_e = keep_v[graph.tail]
    if np.any(keep_e != keep_v[graph.head]):
        raise ValueError("drop_vertices: an edge joins a dropped and a kept vertex")
    new_vertex = np.cumsum(keep_v) - 1
    p = graph.pruning
    kept = p.kept.copy()
    kept[graph.particle[drop]] = False
    pruning = Pruning(kept=kept, n_rattlers=p.n_rattlers, n_dangling=p.n_dangling,
                      n_floating=p.n_floating + int(np.count_nonzero(drop)))
    sub = NetworkGraph(
        positions=np.compress(keep_v, graph.positions, axis=0),
        vertex_kind=graph.vertex_kind[keep_v], particle=graph.particle[keep_v],
        wall_of_vertex=graph.wall_of_vertex[keep_v],
        tail=new_vertex[graph.tail[keep_e]].astype(graph.tail.dtype),
        head=new_vertex[graph.head[keep_e]].astype(graph.head.dtype),
        edge_vector=np.compress(keep_e, graph.edge_vector, axis=0),
        shift=np.compress(keep_e, graph.shift, axis=0), edge_kind=graph.edge_kind[keep_e],
        contact=graph.contact[keep_e], periodic=graph.periodic,
        cell_matrix=graph.cell_matrix, pruning=pruning)
    return sub, keep_e


def _adjacency(rows: np.ndarray, cols: np.ndarray, n: int):
    """Sparse adjacency for scipy's csgraph: CSR, int32 indices, float64 data (what
    csgraph converts to anyway), built by one counting sort."""
    if n < 2 ** 31 - 1 and len(rows) < 2 ** 31 - 1:
        try:
            from scipy.sparse import csr_matrix
            from scipy.sparse._sparsetools import coo_tocsr
            m = len(rows)
            indptr = np.empty(n + 1, np.int32)
            indices = np.empty(m, np.int32)
            data = np.empty(m)
            coo_tocsr(n, n, m, rows.astype(np.int32), cols.astype(np.int32), np.ones(m),
                      indptr, indices, data)
            return csr_matrix((data, indices, indptr), shape=(n, n))
        except (ImportError, TypeError, ValueError):  # pragma: no cover - scipy internals
            pass
    from scipy.sparse import coo_matrix
    return coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))


def build_graph(snapshot: Snapshot, floating: bool = True,
                pruning: Pruning | None = None) -> NetworkGraph:
    """Lay out the vertices and edges of the snapshot's load-bearing contact network
    (``floating``: see :func:`prune`). ``pruning``: :func:`prune` of a snapshot with the
    same particles and contacts (ids, pairs and wall contacts, in the same rows), which is
    this one's: the pruning depends on which pairs touch, nothing else."""
    if pruning is None:
        pruning = prune(snapshot, floating)
    kept = pruning.kept
    if kept.sum() < 3:
        raise NetworkError("fewer than three load-bearing particles: no contact network "
                           f"({pruning.n_rattlers} rattlers, {pruning.n_dangling} in dangling "
                           "chains)", file=snapshot.source, frame=snapshot.frame,
                           timestep=snapshot.timestep)
    i1, i2 = snapshot.contact_indices()
    compiled = kernel.get()
    # The network's vertex numbers, image shifts and contact rows are int32 (half the memory
    # of a frame's largest arrays) where they fit, which they do but for absurd inputs.
    m = len(i1)
    index_type = np.int32 if m < 2 ** 31 - 1 else np.int64
    n_wall = 0 if snapshot.wall_contacts is None else len(snapshot.wall_contacts)
    vertex_type = np.int32 if snapshot.n_particles + n_wall + 4 < 2 ** 31 - 1 else np.int64
    in_kernel = compiled is not None and vertex_type is np.int32
    # int32 for the kernel: its two lookups a contact read half the bytes at random
    row_type = np.int32 if in_kernel else np.int64
    vertex_of_row = np.full(snapshot.n_particles, -1, row_type)
    rows = np.flatnonzero(kept)
    vertex_of_row[rows] = np.arange(len(rows), dtype=row_type)

    if in_kernel:
        # one pass; the rows past the edges are never touched
        tail, head = np.empty(m, np.int32), np.empty(m, np.int32)
        vec = np.empty((m, 2))
        args = (np.ascontiguousarray(i1, np.int64), np.ascontiguousarray(i2, np.int64),
                vertex_of_row, np.ascontiguousarray(snapshot.positions, np.float64),
                bool(snapshot.cell.periodic),
                np.ascontiguousarray(snapshot.cell.matrix, np.float64),
                np.ascontiguousarray(snapshot.contact_shifts(), np.int64), tail, head, vec)
        # l computed in the pass, as Snapshot.branch_vectors does (the same numbers)
        shift, contact_rows = np.empty((m, 2), index_type), np.empty(m, index_type)
        n_edges = compiled.network_edges(*args, shift, contact_rows)
        if n_edges < 0:  # a shift beyond int32
            shift = np.empty((m, 2), np.int64)
            n_edges = compiled.network_edges(*args, shift, contact_rows)
        tail, head, contact_rows = tail[:n_edges], head[:n_edges], contact_rows[:n_edges]
        vec, shift = vec[:n_edges], shift[:n_edges]
    else:
        keep_c = kept[i1] & kept[i2]
        contact_rows = np.flatnonzero(keep_c).astype(index_type)
        tail = vertex_of_row[i1[keep_c]]
        head = vertex_of_row[i2[keep_c]]
        # compress/take along axis 0: ~5x faster than boolean or fancy row indexing
        vec = np.compress(keep_c, snapshot.branch_vectors(), axis=0)
        shift = np.compress(keep_c, snapshot.contact_shifts(), axis=0)
        if len(shift) and -2 ** 31 < shift.min() and shift.max() < 2 ** 31 - 1:
            shift = shift.astype(np.int32)
    if snapshot.contacts.branch is not None:
        # the graph holds its copy and the stress uses the contacts' own branch vectors:
        # let the snapshot recompute them if asked again (an (M, 2) array less to hold)
        snapshot._cache.pop("branch_vectors", None)

    positions = [np.take(snapshot.positions, rows, axis=0)]
    # kinds and wall indices are small: int8 (8x less memory than the default int64)
    vertex_kind = [np.full(len(rows), PARTICLE, np.int8)]
    particle = [rows]
    wall_of_vertex = [np.full(len(rows), -1, np.int8)]
    tails, heads, vecs, shifts = [tail], [head], [vec], [shift]
    kinds, contacts = [np.full(len(tail), CONTACT, np.int8)], [contact_rows]

    if snapshot.walls is not None:
        walls = snapshot.walls
        wall_rows = snapshot.wall_indices()
        keep_w = kept[wall_rows] if len(wall_rows) else np.zeros(0, bool)
        wc_rows = np.flatnonzero(keep_w)
        points = snapshot.wall_contacts.point[wc_rows] if len(wc_rows) else np.zeros((0, 2))
        wall_index = (snapshot.wall_contacts.walls_of(walls)[wc_rows] if len(wc_rows)
                      else np.zeros(0, np.int64))
        points = walls.project(wall_index, points)  # exactly on the wall line
        base = len(rows)
        n_pts = len(points)
        wall_vertices = base + np.arange(n_pts)
        corner_vertices = base + n_pts + np.arange(4)
        positions += [points, walls.corners]
        vertex_kind += [np.full(n_pts, WALL_POINT, np.int8), np.full(4, CORNER, np.int8)]
        particle += [np.full(n_pts + 4, -1)]
        wall_of_vertex += [wall_index.astype(np.int8), np.full(4, -1, np.int8)]
        # particle -> wall point edges
        p_vertices = vertex_of_row[wall_rows[wc_rows]]
        tails.append(p_vertices)
        heads.append(wall_vertices)
        vecs.append(points - snapshot.positions[wall_rows[wc_rows]])
        shifts.append(np.zeros((n_pts, 2), np.int64))
        kinds.append(np.full(n_pts, WALL, np.int8))
        contacts.append(wc_rows)
        # boundary sides, counter-clockwise: bottom (y=ylo) left->right, right wall upwards,
        # top right->left, left wall downwards; corners close each wall.
        corner = walls.corners
        side_t, side_h = [], []
        all_pos = np.concatenate([points, corner])
        for wall_id, start, end, axis, sign in ((2, 0, 1, 0, 1), (1, 1, 2, 1, 1),
                                                (3, 2, 3, 0, -1), (0, 3, 0, 1, -1)):
            on_wall = np.flatnonzero(wall_index == wall_id)
            order = on_wall[np.argsort(sign * points[on_wall, axis], kind="stable")]
            chain = np.concatenate([[n_pts + start], order, [n_pts + end]])
            side_t.append(chain[:-1])
            side_h.append(chain[1:])
        side_t = np.concatenate(side_t)
        side_h = np.concatenate(side_h)
        tails.append(base + side_t)
        heads.append(base + side_h)
        vecs.append(all_pos[side_h] - all_pos[side_t])
        shifts.append(np.zeros((len(side_t), 2), np.int64))
        kinds.append(np.full(len(side_t), SIDE, np.int8))
        contacts.append(np.full(len(side_t), -1))

    def cat(parts, dtype=None):
        # one part (periodic cell): no copy; 10^6-row copies cost page faults, not just time
        out = parts[0] if len(parts) == 1 else np.concatenate(parts)
        return out if dtype is None else out.astype(dtype, copy=False)

    return NetworkGraph(
        positions=cat(positions), vertex_kind=cat(vertex_kind, np.int8),
        particle=cat(particle), wall_of_vertex=cat(wall_of_vertex, np.int8),
        tail=cat(tails, vertex_type), head=cat(heads, vertex_type),
        edge_vector=cat(vecs), shift=cat(shifts, shift.dtype),
        edge_kind=cat(kinds, np.int8), contact=cat(contacts, contact_rows.dtype),
        periodic=snapshot.cell.periodic, cell_matrix=snapshot.cell.matrix, pruning=pruning)


__all__ = ["Pruning", "NetworkGraph", "prune", "floating_vertices", "drop_vertices", "build_graph"]
