"""What a tessellation of the contact network yields, whichever implementation made it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Relative tolerance of the area checks: the face areas of a valid embedding add up to the
# cell (or the boundary polygon) to round-off; crossing contacts break this by O(1).
AREA_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Tessellation:
    """Faces (polygons) of the contact network and the polygon vector of every edge.

    * ``left_face[e]`` / ``right_face[e]``: faces on either side of edge e, looking along its
      contact vector l (tail to head). The outer face of a planar network is ``outer_face``
      (-1 on the torus).
    * ``face_area`` and ``face_centroid`` (the polygon's centre of gravity, in the image of the
      face's first vertex) for every face; the outer face has a negative area.
    * ``polygon_vectors[e]`` = h^c = -e_jk g_k^c, eq. (20), with g^c from the centroid of the
      left polygon to that of the right polygon (boundary sides use their midpoint for the
      outer side, eq. (17)).
    * ``area``: S, the area tessellated (cell area on the torus, enclosed area on the plane).
    * ``rotation``: the rotation system the faces were walked on (next half-edge of every
      half-edge, 2e along edge e and 2e + 1 against it), when the compiled kernel made it;
      the next frame's network checks it rather than sorting again (``ContactNetwork.
      compute(..., like=)``), and while it holds takes ``half_edge_face`` over rather than
      walking round every face again. None otherwise.
    * ``half_edge_face``: with ``rotation``, the face of every half-edge (``left_face`` and
      ``right_face`` are its even and odd entries). None otherwise.
    """

    left_face: np.ndarray
    right_face: np.ndarray
    face_area: np.ndarray
    face_centroid: np.ndarray
    face_size: np.ndarray
    polygon_vectors: np.ndarray
    outer_face: int
    area: float
    rotation: np.ndarray | None = None
    half_edge_face: np.ndarray | None = None

    @property
    def n_faces(self) -> int:
        """Number of faces, the outer face included (planar)."""
        return len(self.face_area)

    @property
    def n_polygons(self) -> int:
        """Number of bounded polygons."""
        return self.n_faces - (1 if self.outer_face >= 0 else 0)


def polygon_vector_from_gap(g: np.ndarray) -> np.ndarray:
    """h_j = -e_jk g_k, Kruyt & Rothenburg (1996), eq. (20): g turned by +90 degrees."""
    return np.column_stack([-g[:, 1], g[:, 0]])


__all__ = ["AREA_TOLERANCE", "Tessellation", "polygon_vector_from_gap"]
