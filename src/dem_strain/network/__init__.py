"""The contact network of a snapshot and its tessellation into polygons.

>>> net = ContactNetwork().compute(snapshot)
>>> net.polygon_vectors, net.branch_vectors, net.area

One class, two tessellation methods: ``"fast"`` (vectorised numpy/scipy, the default) and
``"reference"`` (networkx ``PlanarEmbedding`` + shapely polygons, readable, slow).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import kernel
from ..computed import computed
from ..errors import NetworkError
from ..snapshot import Snapshot
from . import fast
from .graph import CONTACT, CORNER, PARTICLE, SIDE, WALL, WALL_POINT, NetworkGraph, build_graph
from .tessellation import Tessellation

def _same_contacts(like: "ContactNetwork", snapshot: Snapshot) -> bool:
    """Whether ``snapshot`` has the particles and contacts of ``like``'s snapshot, in the
    same rows (then its pruning is ``like``'s), and ``like`` was made by the compiled
    kernel (its pruning by union-find, its rotation system kept)."""
    old = like._snapshot
    if (old is None or like._tess is None or like._tess.rotation is None
            or like._tess.half_edge_face is None):
        return False
    if old is snapshot:
        return True
    if (old.n_particles != snapshot.n_particles or old.n_contacts != snapshot.n_contacts
            or old.cell.periodic != snapshot.cell.periodic
            or (old.walls is None) != (snapshot.walls is None)
            or (old.wall_contacts is None) != (snapshot.wall_contacts is None)):
        return False
    a, b = old.contacts, snapshot.contacts
    if not (kernel.equal_integers(a.id1, b.id1) and kernel.equal_integers(a.id2, b.id2)
            and kernel.equal_integers(old.ids, snapshot.ids)):
        return False
    if old.wall_contacts is not None:
        # the pruning counts wall contacts by particle (graph.prune: wall_indices)
        return kernel.equal_integers(old.wall_contacts.particle,
                                     snapshot.wall_contacts.particle)
    return True


def _reference_tessellate(graph: NetworkGraph) -> Tessellation:
    from . import reference  # networkx + shapely: imported only when asked for
    return reference.tessellate(graph)


METHODS = {"fast": fast.tessellate, "reference": _reference_tessellate}

__all__ = ["ContactNetwork", "HalfEdgeFrames", "NetworkGraph", "Tessellation", "METHODS",
           "CONTACT", "WALL", "SIDE", "PARTICLE", "WALL_POINT", "CORNER"]


class ContactNetwork:
    """Load-bearing contact network of one snapshot, tessellated into polygons.

    ``compute(snapshot)`` returns self; results are read-only properties. Errors name the
    snapshot's file and frame.
    """

    def __init__(self, method: str = "fast"):
        if method not in METHODS:
            raise ValueError(f"unknown tessellation method {method!r}; use one of {list(METHODS)}")
        self.method = method
        self._snapshot: Snapshot | None = None
        self._graph: NetworkGraph | None = None
        self._tess: Tessellation | None = None
        self._frames: HalfEdgeFrames | None = None

    def compute(self, snapshot: Snapshot, like: "ContactNetwork | None" = None
                ) -> "ContactNetwork":
        """Prune, lay out and tessellate the network of ``snapshot``.

        ``like``: the network of an earlier frame (a trajectory's previous one). When
        ``snapshot`` has the same particles and contacts (the same ids, pairs and wall
        contacts, in the same rows), its pruning is reused and its rotation system is
        checked in one pass instead of sorted again, and kept when it still holds (no
        particle's contacts changed their order round it). The result is the same to the
        bit as without ``like``."""
        try:
            _require_load_bearing(snapshot)
            graph, tess = self._tessellate(snapshot, like)
        except NetworkError as err:
            if err.file is None and err.frame is None:
                err = err.located(file=snapshot.source, frame=snapshot.frame,
                                  timestep=snapshot.timestep)
                if "contacts cross" in err.problem:
                    err = type(err)(err.problem + _crossing_hint(snapshot), file=err.file,
                                    frame=err.frame, timestep=err.timestep)
            raise err from None
        self._snapshot, self._graph, self._tess = snapshot, graph, tess
        self._frames = None
        return self

    def _rebind(self, snapshot: Snapshot) -> None:
        """Hold ``snapshot`` instead of the one the network was computed on, which has the
        same geometry to the bit (``BegunFrame.same_geometry`` checks): the forces came
        later."""
        self._snapshot = snapshot

    def _tessellate(self, snapshot: Snapshot, like: "ContactNetwork | None" = None
                    ) -> tuple[NetworkGraph, Tessellation]:
        if self.method == "fast":
            if kernel.get() is not None:
                if like is not None and _same_contacts(like, snapshot):
                    graph = build_graph(snapshot, pruning=like.graph.pruning)
                    old, tess = like.graph, like.tessellation
                    if (kernel.equal_integers(graph.tail, old.tail)
                            and kernel.equal_integers(graph.head, old.head)):
                        return graph, fast.tessellate(
                            graph, tess.rotation, (tess.half_edge_face, tess.n_faces))
                    return graph, fast.tessellate(graph)
                # union-find finds the floating clusters at once: one face walk
                graph = build_graph(snapshot)
                return graph, fast.tessellate(graph)
            # Floating clusters are found from the rotation system (Euler's formula), so a
            # connected network needs no connected-components pass (nor scipy).
            return fast.tessellate_main_component(build_graph(snapshot, floating=False))
        graph = build_graph(snapshot)
        return graph, METHODS[self.method](graph)

    # -- access -----------------------------------------------------------------------------
    @computed("_tess", "snapshot")
    def snapshot(self) -> Snapshot:
        return self._snapshot

    @computed("_tess", "snapshot")
    def graph(self) -> NetworkGraph:
        return self._graph

    @computed("_tess", "snapshot")
    def tessellation(self) -> Tessellation:
        return self._tess

    @property
    def area(self) -> float:
        """S: area of the tessellated region (cell or enclosed boundary)."""
        return self.tessellation.area

    @property
    def branch_vectors(self) -> np.ndarray:
        """Contact vectors l of the network's edges (tail to head), (E, 2)."""
        return self.graph.edge_vector

    @property
    def polygon_vectors(self) -> np.ndarray:
        """Polygon vectors h of the network's edges, eq. (20), (E, 2)."""
        return self.tessellation.polygon_vectors

    @property
    def n_rattlers(self) -> int:
        """Particles dropped: rattlers, dangling chains and floating clusters."""
        return self.graph.pruning.n_removed

    @property
    def n_particles(self) -> int:
        """Particles in the network."""
        return int(np.count_nonzero(self.graph.vertex_kind == PARTICLE))

    @property
    def n_contacts(self) -> int:
        """Particle-particle contacts in the network."""
        return int(np.count_nonzero(self.graph.edge_kind == CONTACT))

    @property
    def n_polygons(self) -> int:
        return self.tessellation.n_polygons

    @property
    def coordination(self) -> float:
        """Coordination number of the network: 2 (contacts + wall contacts) / particles."""
        g = self.graph
        ends = np.count_nonzero(g.edge_kind == CONTACT) * 2 + np.count_nonzero(g.edge_kind == WALL)
        return ends / max(self.n_particles, 1)

    @property
    def particle_rows(self) -> np.ndarray:
        """Snapshot rows of the network's particles."""
        g = self.graph
        return g.particle[g.vertex_kind == PARTICLE]

    def half_edge_frames(self) -> "HalfEdgeFrames":
        """Every half-edge in its face's own frame (for per-polygon work: local strain,
        drawing). The walk repeats the fast path's rotation system, whichever method
        tessellated, and is numbered like the tessellation's faces."""
        if self._frames is None:
            self._frames = _half_edge_frames(self.graph, self.tessellation)
        return self._frames

    def euler_characteristic(self) -> int:
        """V - E + F: 0 on the torus, 2 on the plane (outer face counted)."""
        return self.graph.n_vertices - self.graph.n_edges + self.tessellation.n_faces


@dataclass(frozen=True)
class HalfEdgeFrames:
    """Half-edge ``2e`` runs along edge e's l, ``2e + 1`` against it; faces on the left.

    ``face``: tessellation face id of each half-edge; ``next``: the next half-edge round its
    face; ``root``: its face's first half-edge; ``relative``: the tail's position relative to
    the root's tail, in the face's own (unwrapped) frame; ``tail`` and ``vector`` as laid out.
    """

    tail: np.ndarray
    vector: np.ndarray
    next: np.ndarray
    face: np.ndarray
    root: np.ndarray
    relative: np.ndarray
    origin: np.ndarray      # position of the root's tail, per half-edge

    @property
    def absolute(self) -> np.ndarray:
        """Tail positions with each face in one image (that of its root vertex)."""
        return self.origin + self.relative


def _half_edge_frames(g: NetworkGraph, t: Tessellation) -> HalfEdgeFrames:
    tail, vec, shift = fast.half_edges(g)
    nxt = fast.next_half_edge(g, tail, vec)
    n_faces, face = fast.label_cycles(nxt)
    if n_faces != t.n_faces:
        raise NetworkError("face walk disagrees with the tessellation")  # pragma: no cover
    to_tess = np.empty(n_faces, np.int64)
    to_tess[face[0::2]] = t.left_face
    to_tess[face[1::2]] = t.right_face
    root = np.full(n_faces, len(tail), np.int64)
    np.minimum.at(root, face, np.arange(len(tail)))
    m = fast.prefix_shifts(nxt, face, root, shift)
    origin = g.positions[tail[root[face]]]
    rel = g.positions[tail] - origin + m @ g.cell_matrix.T
    return HalfEdgeFrames(tail=tail, vector=vec, next=nxt, face=to_tess[face],
                          root=root[face], relative=rel, origin=origin)


def _require_load_bearing(snapshot: Snapshot) -> None:
    """A frame without a single contact (every particle a rattler) has no network: the
    tensors of such a frame would be numbers that cannot be right."""
    n_wall = 0 if snapshot.wall_contacts is None else len(snapshot.wall_contacts)
    if snapshot.n_contacts == 0 and n_wall == 0:
        raise NetworkError(f"every particle is a rattler: no contact among the "
                           f"{snapshot.n_particles} particles"
                           + (" and no wall contact (are the wall contacts read? "
                              "see --walls)" if snapshot.walls is not None else ""))
    if snapshot.walls is not None and n_wall == 0:
        raise NetworkError(f"no wall contact in a walled assembly of {snapshot.n_particles} "
                           f"particles: nothing touches the walls, so every particle would "
                           f"count as a rattler (are the wall contacts read? see --walls)")


def _crossing_hint(snapshot: Snapshot) -> str:
    """Name two contacts that cross (slow search, only on the error path)."""
    try:
        graph = build_graph(snapshot)
    except NetworkError:
        return ""
    try:
        from shapely import STRtree
        from shapely.geometry import LineString
    except ImportError:  # pragma: no cover - shapely is a dependency
        return ""
    a = graph.positions[graph.tail]
    b = a + graph.edge_vector
    images = [(0.0, 0.0)]
    if graph.periodic:
        images = [tuple(graph.cell_matrix @ np.array([i, j])) for i in (-1, 0, 1)
                  for j in (-1, 0, 1)]
    segs, owner = [], []
    for dx, dy in images:
        off = np.array([dx, dy])
        for e in range(graph.n_edges):
            segs.append(LineString([a[e] + off, b[e] + off]))
            owner.append(e)
    tree = STRtree(segs)
    left, right = tree.query(segs, predicate="crosses")
    for i, j in zip(left, right):
        e1, e2 = owner[i], owner[j]
        if e1 == e2:
            continue
        ends1 = {int(graph.tail[e1]), int(graph.head[e1])}
        ends2 = {int(graph.tail[e2]), int(graph.head[e2])}
        if ends1 & ends2:
            continue
        return (f"; contacts {_name(graph, snapshot, e1)} and {_name(graph, snapshot, e2)} "
                "cross")
    return ""


def _name(graph: NetworkGraph, snapshot: Snapshot, e: int) -> str:
    def vname(v):
        row = graph.particle[v]
        return str(int(snapshot.ids[row])) if row >= 0 else f"wall-point{v}"
    return f"{vname(graph.tail[e])}-{vname(graph.head[e])}"
