"""Vectorised tessellation: sorted half-edges, next-edge permutation, cycle labelling.

No Python loop over particles, contacts or faces; the only loops run log2(longest face)
pointer-jumping passes. Half-edge ``2e`` runs along edge e's contact vector l (tail to head),
``2e + 1`` against it. Faces are traced with the face on the left of each half-edge:
``next(u -> v)`` is the half-edge leaving v that precedes ``v -> u`` counter-clockwise.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from ..errors import NetworkError
from .graph import NetworkGraph
from .tessellation import AREA_TOLERANCE, Tessellation, polygon_vector_from_gap


def half_edges(graph: NetworkGraph):
    """Tail vertex, vector and image shift of the 2E half-edges."""
    e = graph.n_edges
    tail = np.empty(2 * e, np.int64)
    tail[0::2] = graph.tail
    tail[1::2] = graph.head
    vec = np.empty((2 * e, 2))
    vec[0::2] = graph.edge_vector
    vec[1::2] = -graph.edge_vector
    shift = np.empty((2 * e, 2), np.int64)
    shift[0::2] = graph.shift
    shift[1::2] = -graph.shift
    return tail, vec, shift


def next_half_edge(graph: NetworkGraph, tail: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """The rotation system from branch-vector angles, as the next-half-edge permutation."""
    n_he = len(tail)
    angle = np.arctan2(vec[:, 1], vec[:, 0])
    order = np.lexsort((angle, tail))  # by vertex, then counter-clockwise
    rank = np.empty(n_he, np.int64)
    rank[order] = np.arange(n_he)
    degree = np.bincount(tail, minlength=graph.n_vertices)
    start = np.concatenate([[0], np.cumsum(degree)[:-1]])
    sorted_tail = tail[order]
    same = (sorted_tail[1:] == sorted_tail[:-1]) & (np.diff(angle[order]) == 0.0)
    if np.any(same):
        k = int(np.flatnonzero(same)[0])
        raise NetworkError(f"two contacts leave vertex {int(sorted_tail[k])} in exactly the "
                           "same direction: the rotation system is undefined")
    twin = np.arange(n_he) ^ 1
    r = rank[twin]
    v = tail[twin]
    r_prev = np.where(r > start[v], r - 1, start[v] + degree[v] - 1)
    return order[r_prev]


def label_cycles(nxt: np.ndarray) -> tuple[int, np.ndarray]:
    """Label the cycles of a permutation (each cycle is one face)."""
    n = len(nxt)
    adj = csr_matrix((np.ones(n, np.int8), (np.arange(n), nxt)), shape=(n, n))
    return connected_components(adj, directed=True, connection="weak")


def prefix_shifts(nxt: np.ndarray, face: np.ndarray, root: np.ndarray,
                  shift: np.ndarray) -> np.ndarray:
    """Image shift accumulated from each face's root half-edge to the tail of each half-edge.

    List ranking by pointer jumping on the cycle cut open before its root: suffix sums of the
    shifts, then prefix = total - suffix, where total = 0 for a closed (contractible) face.
    """
    n = len(nxt)
    succ = nxt.copy()
    succ[root[face[nxt]] == nxt] = -1   # the half-edge that returns to the root ends the list
    suffix = shift.copy()
    active = succ >= 0
    while active.any():
        idx = np.flatnonzero(active)
        s = succ[idx]
        suffix[idx] += suffix[s]
        succ[idx] = succ[s]
        active = succ >= 0
    return -suffix  # prefix(he) = -suffix(he) on a closed face (see above)


def tessellate(graph: NetworkGraph) -> Tessellation:
    """Faces, areas, centroids and polygon vectors (20) of the network, vectorised."""
    tail, vec, shift = half_edges(graph)
    nxt = next_half_edge(graph, tail, vec)
    n_faces, face = label_cycles(nxt)
    n_he = len(tail)
    # Face root: its smallest half-edge index.
    root = np.full(n_faces, n_he, np.int64)
    np.minimum.at(root, face, np.arange(n_he))

    # A face closes on the torus only if its image shifts sum to zero; otherwise it wraps.
    total = np.zeros((n_faces, 2), np.int64)
    np.add.at(total, face, shift)
    wraps = np.any(total != 0, axis=1)
    if np.any(wraps):
        raise NetworkError(f"{int(wraps.sum())} face(s) of the contact network wrap around the "
                           "periodic cell: the network does not percolate")

    # Tail of every half-edge in its face's frame, relative to the root vertex (small numbers).
    m = prefix_shifts(nxt, face, root, shift)
    pos = graph.positions
    rel = pos[tail] - pos[tail[root[face]]] + m @ graph.cell_matrix.T
    cross = rel[:, 0] * vec[:, 1] - rel[:, 1] * vec[:, 0]
    twice_area = np.bincount(face, weights=cross, minlength=n_faces)
    area = 0.5 * twice_area
    moment = np.column_stack([
        np.bincount(face, weights=(2 * rel[:, 0] + vec[:, 0]) * cross, minlength=n_faces),
        np.bincount(face, weights=(2 * rel[:, 1] + vec[:, 1]) * cross, minlength=n_faces)])
    face_size = np.bincount(face, minlength=n_faces)

    negative = np.flatnonzero(area <= 0)
    outer = -1
    if graph.periodic:
        # a planar patch on the torus: one face (its outside) has negative area, chi = 2
        if len(negative) == 1 and graph.n_vertices - graph.n_edges + n_faces == 2:
            raise NetworkError("the contact network does not percolate: it is an isolated "
                               "patch that spans no period of the cell (V - E + F = 2 on "
                               "the torus)")
        if len(negative):
            raise NetworkError("the contact graph is not planar on the torus: a face has "
                               "non-positive area: contacts cross")
        if graph.n_vertices - graph.n_edges + n_faces != 0:
            raise NetworkError("the contact graph is not a cellular embedding on the torus "
                               f"(V - E + F = {graph.n_vertices - graph.n_edges + n_faces}, "
                               "expected 0): contacts cross or the network does not percolate")
        total_area = float(np.linalg.det(graph.cell_matrix))
    else:
        if len(negative) != 1:
            raise NetworkError(f"the contact graph is not planar: {len(negative)} faces with "
                               "non-positive area (expected one outer face): contacts cross")
        outer = int(negative[0])
        if graph.n_vertices - graph.n_edges + n_faces != 2:
            raise NetworkError("the contact graph is not planar (V - E + F = "
                               f"{graph.n_vertices - graph.n_edges + n_faces}, expected 2): contacts cross")
        total_area = float(-area[outer])
    bounded = area.sum() - (area[outer] if outer >= 0 else 0.0)
    if abs(bounded - total_area) > AREA_TOLERANCE * total_area:
        raise NetworkError(f"polygon areas add up to {bounded:.12g}, not the enclosed area "
                           f"{total_area:.12g}: contacts cross")

    with np.errstate(invalid="ignore", divide="ignore"):
        centroid_rel = moment / (6.0 * area[:, None])
    # Centroid relative to each half-edge's tail; the outer side of a boundary edge uses the
    # edge midpoint (the boundary point x^alpha of eq. (17)).
    to_centroid = centroid_rel[face] - rel
    if outer >= 0:
        on_outer = face == outer
        to_centroid[on_outer] = 0.5 * vec[on_outer]
    # g = V_right - V_left for l along half-edge 2e: left face holds 2e, right face holds 2e+1.
    g = (to_centroid[1::2] + vec[0::2]) - to_centroid[0::2]
    h = polygon_vector_from_gap(g)
    centroid = centroid_rel + pos[tail[root]]
    if outer >= 0:
        centroid[outer] = np.nan
    return Tessellation(left_face=face[0::2], right_face=face[1::2], face_area=area,
                        face_centroid=centroid, face_size=face_size, polygon_vectors=h,
                        outer_face=outer, area=total_area)
