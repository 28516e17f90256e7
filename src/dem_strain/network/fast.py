"""Vectorised tessellation: sorted half-edges, next-edge permutation, cycle labelling.

No Python loop over particles, contacts or faces; the only loops run log2(longest face)
pointer-jumping passes. numpy only: no scipy import on this path (it costs more than the
whole tessellation of a 10^5-disk snapshot). Half-edge ``2e`` runs along edge e's contact vector l (tail to head),
``2e + 1`` against it. Faces are traced with the face on the left of each half-edge:
``next(u -> v)`` is the half-edge leaving v that precedes ``v -> u`` counter-clockwise.
"""

from __future__ import annotations

import numpy as np

from .. import kernel
from ..errors import NetworkError
from .graph import NetworkGraph, drop_vertices, floating_vertices
from .tessellation import AREA_TOLERANCE, Tessellation, polygon_vector_from_gap


def half_edge_tails(graph: NetworkGraph) -> tuple[np.ndarray, np.ndarray]:
    """Tail vertex and vector of the 2E half-edges (2e along l, 2e + 1 against it)."""
    e = graph.n_edges
    tail = np.empty(2 * e, np.int64)
    tail[0::2] = graph.tail
    tail[1::2] = graph.head
    vec = np.empty((2 * e, 2))
    vec[0::2] = graph.edge_vector
    np.negative(graph.edge_vector, out=vec[1::2])
    return tail, vec


def half_edges(graph: NetworkGraph):
    """Tail vertex, vector and image shift of the 2E half-edges."""
    e = graph.n_edges
    tail, vec = half_edge_tails(graph)
    shift = np.empty((2 * e, 2), np.int64)
    shift[0::2] = graph.shift
    shift[1::2] = -graph.shift
    return tail, vec, shift


def _same_direction(vertex: int) -> NetworkError:
    return NetworkError(f"two contacts leave vertex {int(vertex)} in exactly the "
                        "same direction: the rotation system is undefined")


def next_half_edge(graph: NetworkGraph, tail: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """The rotation system from branch-vector angles, as the next-half-edge permutation."""
    n_he = len(tail)
    if n_he == 0:
        return np.zeros(0, np.int64)
    angle = pseudo_angle(vec)
    order, sorted_tail, sorted_angle, new_vertex = _order_by_vertex_and_angle(tail, angle)
    same = None if sorted_tail is None else ~new_vertex & (sorted_angle[1:] == sorted_angle[:-1])
    if same is not None and np.any(same):
        raise _same_direction(sorted_tail[int(np.flatnonzero(same)[0])])
    # In sorted order the half-edge before position k (clockwise neighbour at its vertex) is
    # at k - 1, or at the end of the vertex's run for the run's first one.
    starts = np.r_[0, np.flatnonzero(new_vertex) + 1]
    ends = np.r_[starts[1:] - 1, n_he - 1]
    prev_pos = np.arange(-1, n_he - 1, dtype=np.int64)
    prev_pos[starts] = ends
    prev = np.empty(n_he, np.int64)
    prev[order] = order[prev_pos]
    # next(u -> v) = the half-edge before the twin v -> u at v; twins are 2e, 2e + 1.
    return prev.reshape(-1, 2)[:, ::-1].reshape(-1)


def pseudo_angle(vec: np.ndarray) -> np.ndarray:
    """A strictly increasing function of the angle atan2(y, x) in (-2, 2]: orders directions
    counter-clockwise from -x like atan2, at a fraction of its cost."""
    x, y = vec[:, 0], vec[:, 1]
    r = np.abs(x)
    r += np.abs(y)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = x / r
    np.subtract(1.0, p, out=p)
    np.copysign(p, y, out=p)
    p[r == 0.0] = 0.0  # a zero vector: atan2(0, 0) = 0 too
    return p


def _order_by_vertex_and_angle(tail: np.ndarray, angle: np.ndarray):
    """``np.lexsort((angle, tail))`` and the sorted tails and angles.

    Fast path: one stable argsort of the float key tail*16 + angle (|angle| <= 2). Rounding
    is monotone, so the key never reorders two angles at a vertex, it can only tie them;
    vertices are >= 12 apart in the key. Without ties the order is exactly lexsort's, and a
    key step > 8 marks a new vertex. Returns (order, sorted tails or None, sorted angles or
    None, new-vertex flags between consecutive sorted half-edges)."""
    if float(tail.max()) * 16.0 < 2.0 ** 40:
        key = tail * 16.0
        key += angle
        order = np.argsort(key, kind="stable")
        step = np.diff(key[order])
        if not np.any(step == 0.0):
            return order, None, None, step > 8.0
    order = np.lexsort((angle, tail))
    t, a = tail[order], angle[order]
    new_vertex = t[1:] != t[:-1]
    return order, t, a, new_vertex


def label_cycles(nxt: np.ndarray) -> tuple[int, np.ndarray]:
    """Label the cycles of a permutation (each cycle is one face): (count, labels), labels
    numbered in order of each cycle's smallest member.

    Pointer jumping: after k passes ``low[i]`` is the smallest of the 2^k successors of i;
    once a pass changes nothing it never will (the window's minimum is its cycle's), so
    the loop runs about log2(longest face) + 1 passes.
    """
    n = len(nxt)
    if n == 0:
        return 0, np.zeros(0, np.int64)
    itype = np.int32 if n < 2 ** 31 - 1 else np.int64  # half the bytes to gather
    ident = np.arange(n, dtype=itype)
    jump = nxt.astype(itype)
    low = np.minimum(ident, jump)
    # two buffers each, swapped: fresh arrays would cost a page fault per 4 kB every pass;
    # mode="clip" lets take write into `out` unbuffered (the indices are valid anyway)
    spare = np.take(jump, jump)
    jump, spare = spare, jump
    new = np.empty_like(low)
    while True:
        np.take(low, jump, out=new, mode="clip")
        np.minimum(new, low, out=new)
        if np.array_equal(new, low):
            break
        low, new = new, low
        np.take(jump, jump, out=spare, mode="clip")
        jump, spare = spare, jump
    roots = np.flatnonzero(low == ident)
    number = np.empty(n, np.int64)
    number[roots] = np.arange(len(roots))
    return len(roots), number[low]


def prefix_shifts(nxt: np.ndarray, face: np.ndarray, root: np.ndarray,
                  shift: np.ndarray) -> np.ndarray:
    """Image shift accumulated from each face's root half-edge to the tail of each half-edge.

    List ranking by pointer jumping on the cycle cut open before its root: suffix sums of the
    shifts, then prefix = total - suffix, where total = 0 for a closed (contractible) face.
    """
    crossing = np.flatnonzero((shift[:, 0] != 0) | (shift[:, 1] != 0))
    return _prefix_on(nxt, face, root, crossing, lambda he: shift[he])


def _edge_shift_of(edge_shift: np.ndarray):
    """Image shift of half-edges from the edges' (2e: +shift, 2e + 1: -shift), on demand."""
    return lambda he: edge_shift[he >> 1] * (1 - 2 * (he & 1))[:, None]


def _prefix_on(nxt, face, root, crossing, shift_of) -> np.ndarray:
    """:func:`prefix_shifts` given the half-edges with a non-zero shift and their shifts."""
    n = len(nxt)
    out = np.zeros((n, 2), np.int64)
    # Only faces with a half-edge crossing the cell boundary have non-zero prefixes: work on
    # their half-edges alone (a few per cent of a large network).
    if len(crossing) == 0:
        return out
    hot = np.zeros(len(root), bool)
    hot[face[crossing]] = True
    sub = np.flatnonzero(hot[face])
    local = np.full(n, -1, np.int64)
    local[sub] = np.arange(len(sub))
    nxt_sub = nxt[sub]
    succ = local[nxt_sub]
    succ[root[face[nxt_sub]] == nxt_sub] = -1   # the half-edge back to the root ends the list
    suffix = shift_of(sub)
    active = np.flatnonzero(succ >= 0)
    while len(active):
        s = succ[active]
        suffix[active] += suffix[s]
        succ[active] = succ[s]
        active = active[succ[active] >= 0]
    out[sub] = -suffix  # prefix(he) = -suffix(he) on a closed face (see above)
    return out


def face_roots(face: np.ndarray, n_faces: int) -> np.ndarray:
    """Root of every face: its smallest half-edge index."""
    n = len(face)
    if n and n_faces:
        # Cycle labels numbered in order of their smallest member (how scipy labels them):
        # the roots are where the running maximum of the labels steps up. Checked.
        cummax = np.maximum.accumulate(face)
        first = np.flatnonzero(np.r_[True, cummax[1:] > cummax[:-1]])
        if len(first) == n_faces and np.array_equal(face[first], np.arange(n_faces)):
            return first
    root = np.full(n_faces, n, np.int64)
    np.minimum.at(root, face, np.arange(n))
    return root


def _kernel_for(graph: NetworkGraph):
    """The compiled kernel, if there is one and the vertices and half-edges fit its int32
    indices."""
    fits = 2 * graph.n_edges < 2 ** 31 - 1 and graph.n_vertices < 2 ** 31 - 1
    return kernel.get() if fits else None


def tessellate(graph: NetworkGraph, rotation: np.ndarray | None = None,
               faces: tuple[np.ndarray, int] | None = None) -> Tessellation:
    """Faces, areas, centroids and polygon vectors (20) of the network, vectorised.
    ``rotation``: a rotation system to try first (that of the frame before, when the
    network has its edges, in its order): used when it is the one the sort would give
    (checked by the kernel in one pass), else the sort runs; ``faces``: (the face of each
    half-edge, the number of faces) that the walk on ``rotation`` gave, taken over when it
    is used. The same result either way."""
    compiled = _kernel_for(graph)
    if compiled is not None:
        return _faces_compiled(compiled, graph, _walk_compiled(compiled, graph, rotation,
                                                               faces))
    tail, vec = half_edge_tails(graph)  # shifts: only where faces cross the cell (below)
    nxt = next_half_edge(graph, tail, vec)
    n_faces, face = label_cycles(nxt)
    return _faces(graph, tail, vec, nxt, n_faces, face)


def tessellate_main_component(graph: NetworkGraph) -> tuple[NetworkGraph, Tessellation]:
    """:func:`tessellate` for a graph pruned of rattlers and dangling chains but not of
    floating clusters (``build_graph(..., floating=False)``): returns the graph of the main
    component and its tessellation.

    Euler's formula tells whether there is more than one component: every cluster that
    floats inside a pore adds 2 to V - E + F (0 on the torus, 2 in the plane, for one
    cellular component). Only then are the connected components computed, and the floating
    ones' vertices, edges and faces dropped from the rotation system already built: the
    faces of the main component do not change.
    """
    compiled = _kernel_for(graph)
    if compiled is not None:
        return _main_component_compiled(compiled, graph)
    tail, vec = half_edge_tails(graph)
    nxt = next_half_edge(graph, tail, vec)
    n_faces, face = label_cycles(nxt)
    floating = None
    if graph.n_vertices - graph.n_edges + n_faces <= (0 if graph.periodic else 2):
        try:
            return graph, _faces(graph, tail, vec, nxt, n_faces, face)
        except NetworkError:
            # a floating cluster whose own contacts cross hides from Euler's formula; with
            # none, the network itself is at fault and this error stands
            floating = floating_vertices(graph)
            if not floating.any():
                raise
    # Memory: at 10^6 disks each of these is ~100 MB; the graph passed in is dropped below
    # by rebinding (the caller hands over a temporary).
    del tail, vec
    if floating is None:
        floating = floating_vertices(graph)
    if floating.any():
        graph, keep_edge = drop_vertices(graph, floating)
        keep = np.repeat(keep_edge, 2)  # half-edges 2e, 2e + 1
        del keep_edge
        nxt = (np.cumsum(keep) - 1)[nxt[keep]]
        used = np.zeros(n_faces, bool)
        used[face[keep]] = True  # whole faces go: each lies in one component
        face = (np.cumsum(used) - 1)[face[keep]]
        n_faces = int(used.sum())
        del keep, used
    tail, vec = half_edge_tails(graph)
    # the pruned graph decides now, and words the error if it still fails
    return graph, _faces(graph, tail, vec, nxt, n_faces, face)


def _main_component_compiled(compiled, graph: NetworkGraph
                             ) -> tuple[NetworkGraph, Tessellation]:
    """:func:`tessellate_main_component` by the compiled kernel. A floating cluster found
    by Euler's formula is dropped and the smaller graph walked again: each vertex keeps its
    rotation, so the faces of the main component are the same."""
    walk = _walk_compiled(compiled, graph)
    floating = None
    if graph.n_vertices - graph.n_edges + walk.n_faces <= (0 if graph.periodic else 2):
        try:
            return graph, _faces_compiled(compiled, graph, walk)
        except NetworkError:
            floating = floating_vertices(graph)  # as in the numpy path
            if not floating.any():
                raise
    del walk
    if floating is None:
        floating = floating_vertices(graph)
    if floating.any():
        graph, _ = drop_vertices(graph, floating)
    return graph, _faces_compiled(compiled, graph, _walk_compiled(compiled, graph))


class _Walk:
    """What the kernel's face walk returns (arrays over half-edges; per face: the first
    ``n_faces`` rows; the polygon vectors per edge)."""

    def __init__(self, n_faces, wrapping, face, size, area, centroid, h, nxt):
        self.n_faces, self.wrapping = n_faces, wrapping
        self.face, self.h, self.nxt = face, h, nxt
        self.size, self.area = size[:n_faces], area[:n_faces]
        self.centroid = centroid[:n_faces]


def _walk_compiled(compiled, graph: NetworkGraph, rotation: np.ndarray | None = None,
                   faces: tuple[np.ndarray, int] | None = None) -> _Walk:
    """Rotation system and face walk by the kernel: the same permutation and face numbers
    as :func:`next_half_edge` and :func:`label_cycles`, the face sums of :func:`_face_sums`
    (in its order, by half-edge), the areas, centroids and the polygon vectors (20) of
    :func:`_polygon_vectors` (the outer face: the one of non-positive area, checked by the
    caller). No half-edge arrays: the kernel reads the edges. ``rotation``: see
    :func:`tessellate` (kept only when it is next_half_edges' permutation to the bit; then
    ``faces``, its walk's labels, spare the walk its chase round every face)."""
    tail = np.ascontiguousarray(graph.tail, np.int32)  # no copy: the graph's are int32
    head = np.ascontiguousarray(graph.head, np.int32)
    vec = np.ascontiguousarray(graph.edge_vector, np.float64)
    n = 2 * len(tail)
    if (rotation is not None and rotation.dtype == np.int32 and len(rotation) == n
            and rotation.flags.c_contiguous
            and compiled.rotation_holds(tail, head, vec, graph.n_vertices, rotation)):
        nxt = rotation  # read only, by the walk and the next frame's check
        if faces is not None and not (faces[0].dtype == np.int32 and len(faces[0]) == n
                                      and faces[0].flags.c_contiguous):
            faces = None
    else:
        faces = None
        nxt = np.empty(n, np.int32)  # int32: half the memory (the caller checked the size)
        tie = compiled.next_half_edges(tail, head, vec, graph.n_vertices, nxt)
        if tie >= 0:
            raise _same_direction(tie)
    # per face: only the first n_faces rows are written (and so take memory)
    face, size, area, centroid = (np.empty(n, np.int32), np.empty(n, np.int64), np.empty(n),
                                  np.empty((n, 2)))
    h = np.empty((len(tail), 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        known = () if faces is None else (faces[0], int(faces[1]))
        n_faces, wrapping = compiled.walk_faces(
            tail, head, vec, _shift_for_kernel(graph.shift), nxt,
            np.ascontiguousarray(graph.positions, np.float64),
            np.ascontiguousarray(graph.cell_matrix, np.float64), face, size, area, centroid, h,
            *known)
    return _Walk(n_faces, wrapping, face, size, area, centroid, h, nxt)


def _shift_for_kernel(shift: np.ndarray) -> np.ndarray:
    """The edges' image shifts as the walk reads them: int32 or int64, contiguous."""
    if shift.dtype == np.int32 and shift.flags.c_contiguous:
        return shift
    return np.ascontiguousarray(shift, np.int64)


def _faces_compiled(compiled, graph: NetworkGraph, walk: _Walk) -> Tessellation:
    """:func:`_faces` from the kernel's walk: the same checks, areas, centroids and polygon
    vectors (20)."""
    if walk.wrapping:
        raise _wrapping(walk.wrapping)
    n_faces, face = walk.n_faces, walk.face
    outer, total_area = _check_embedding(graph, walk.area, n_faces)
    centroid = walk.centroid
    if outer >= 0:
        centroid[outer] = np.nan
    walk.nxt.flags.writeable = False  # the next frame's network may walk on them
    face.flags.writeable = False
    return Tessellation(left_face=face[0::2], right_face=face[1::2], face_area=walk.area,
                        face_centroid=centroid, face_size=walk.size,
                        polygon_vectors=walk.h, outer_face=outer, area=total_area,
                        rotation=walk.nxt, half_edge_face=face)


def _faces(graph: NetworkGraph, tail: np.ndarray, vec: np.ndarray, nxt: np.ndarray,
           n_faces: int, face: np.ndarray) -> Tessellation:
    """Geometry of the faces given by the cycles of ``nxt``: the checks, areas, centroids
    and polygon vectors (20)."""
    root = face_roots(face, n_faces)
    rel, area, moment, face_size = _face_sums(graph, tail, vec, nxt, n_faces, face, root)
    root_pos = np.take(graph.positions, np.take(tail, root), axis=0)
    outer, total_area = _check_embedding(graph, area, n_faces)
    with np.errstate(invalid="ignore", divide="ignore"):
        centroid_rel = moment / (6.0 * area[:, None])
    h = _polygon_vectors(face, rel, vec, centroid_rel, outer)
    centroid = centroid_rel + root_pos
    if outer >= 0:
        centroid[outer] = np.nan
    return Tessellation(left_face=face[0::2], right_face=face[1::2], face_area=area,
                        face_centroid=centroid, face_size=face_size, polygon_vectors=h,
                        outer_face=outer, area=total_area)


def _wrapping(count: int) -> NetworkError:
    return NetworkError(f"{int(count)} face(s) of the contact network wrap around the "
                        "periodic cell: the network does not percolate")


def _face_sums(graph: NetworkGraph, tail: np.ndarray, vec: np.ndarray, nxt: np.ndarray,
               n_faces: int, face: np.ndarray, root: np.ndarray):
    """numpy: each half-edge's tail in its face's frame (relative to the root's tail), the
    face areas (shoelace), first moments and sizes."""
    # Image shifts: only the few half-edges crossing the cell boundary have any.
    es = graph.shift
    ce = np.flatnonzero((es[:, 0] != 0) | (es[:, 1] != 0))
    crossing = np.concatenate([2 * ce, 2 * ce + 1])
    shift_of = _edge_shift_of(es)

    # A face closes on the torus only if its image shifts sum to zero; otherwise it wraps.
    cs = shift_of(crossing)
    wraps = (np.bincount(face[crossing], weights=cs[:, 0], minlength=n_faces) != 0) | \
        (np.bincount(face[crossing], weights=cs[:, 1], minlength=n_faces) != 0)
    if np.any(wraps):
        raise _wrapping(wraps.sum())

    # Tail of every half-edge in its face's frame, relative to the root vertex (small numbers).
    m = _prefix_on(nxt, face, root, crossing, shift_of)
    # np.take(..., axis=0): row gathers of (n, 2) arrays ~6x faster than fancy indexing
    pos = graph.positions
    root_pos = np.take(pos, np.take(tail, root), axis=0)
    rel = np.take(pos, tail, axis=0)
    rel -= np.take(root_pos, face, axis=0)
    moved = np.flatnonzero((m[:, 0] != 0) | (m[:, 1] != 0))
    rel[moved] += m[moved] @ graph.cell_matrix.T
    cross = rel[:, 0] * vec[:, 1] - rel[:, 1] * vec[:, 0]
    twice_area = np.bincount(face, weights=cross, minlength=n_faces)
    area = 0.5 * twice_area
    moment = np.column_stack([
        np.bincount(face, weights=(2 * rel[:, 0] + vec[:, 0]) * cross, minlength=n_faces),
        np.bincount(face, weights=(2 * rel[:, 1] + vec[:, 1]) * cross, minlength=n_faces)])
    face_size = np.bincount(face, minlength=n_faces)
    return rel, area, moment, face_size


def _check_embedding(graph: NetworkGraph, area: np.ndarray, n_faces: int):
    """The outer face (-1 on the torus) and the area tessellated; NetworkError unless the
    faces are those of a cellular embedding (Euler's formula, signs and sum of areas)."""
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
        (a, b), (c, d) = graph.cell_matrix.tolist()
        total_area = a * d - b * c  # the cell's area (np.linalg.det: ~10 us of calls)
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
    return outer, total_area


def _polygon_vectors(face: np.ndarray, rel: np.ndarray, vec: np.ndarray,
                     centroid_rel: np.ndarray, outer: int) -> np.ndarray:
    """numpy: polygon vectors (20) from the face centroids and the half-edge frames."""
    # Centroid relative to each half-edge's tail; the outer side of a boundary edge uses the
    # edge midpoint (the boundary point x^alpha of eq. (17)).
    to_centroid = np.take(centroid_rel, face, axis=0)
    to_centroid -= rel
    if outer >= 0:
        on_outer = face == outer
        to_centroid[on_outer] = 0.5 * vec[on_outer]
    # g = V_right - V_left for l along half-edge 2e: left face holds 2e, right face holds 2e+1.
    g = to_centroid[1::2] + vec[0::2]
    g -= to_centroid[0::2]
    return polygon_vector_from_gap(g)


__all__ = ["half_edge_tails", "half_edges", "next_half_edge", "pseudo_angle", "label_cycles",
           "prefix_shifts", "face_roots", "tessellate", "tessellate_main_component"]
