"""The 2D snapshot model: a cell, particles, contacts and (optionally) wall contacts.

A :class:`Snapshot` is what every reader produces and what the contact network consumes.
It reads no file format and imports no LAMMPS, but it follows LAMMPS's conventions, and
the one convention that spans two snapshots, a box flip, is handled here
(:func:`continue_cell`). Conventions:

* ``Contacts.force[c]`` is the force on particle ``id1`` exerted by particle ``id2``.
* ``Contacts.branch[c]`` is ``x(id1) - x(id2)`` of the *interacting image* (LAMMPS's
  ``dx, dy``); the paper's contact vector is ``l = -branch``, from id1 to id2.
* Image flags ``image`` make unwrapped positions ``positions + H @ image``.
* The cell matrix ``H`` has the cell vectors as columns: ``a = (lx, 0)``, ``b = (xy, ly)``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from . import kernel
from .errors import DemStrainWarning, InputError

# A branch vector that misses the positions by more than this fraction of its own length
# belongs to another pair or another frame. (A dump of a deforming run prints the box after
# the step's deformation while dx dy come from the force computation: a small mismatch of
# order the per-step strain times the cell size is normal, so this is not round-off.)
BRANCH_TOLERANCE = 1e-2


def _times(matrix: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rows ``matrix @ v[k]`` of an (M, 2) array, column by column: for 10^6 rows several
    times faster than ``v @ matrix.T``."""
    (a, b), (c, d) = matrix
    out = np.empty((len(v), 2))
    x, y = v[:, 0], v[:, 1]
    np.multiply(x, a, out=out[:, 0])
    out[:, 0] += b * y
    np.multiply(y, d, out=out[:, 1])
    if c != 0.0:
        out[:, 1] += c * x
    return out


def _all_finite(values: np.ndarray) -> bool:
    """Whether no value is NaN or infinite. A finite sum says so in one pass without a
    temporary (any NaN or infinity makes the sum one); an infinite sum may be an overflow of
    finite values, and then each value is looked at."""
    with np.errstate(over="ignore", invalid="ignore"):
        if np.isfinite(np.sum(values)):
            return True
    return bool(np.all(np.isfinite(values)))


@dataclass(frozen=True)
class Cell:
    """A 2D simulation cell: origin and the matrix whose columns are the cell vectors.

    ``periodic`` is True for a cell periodic in x and y (orthogonal or triclinic); False for
    a non-periodic box (walls, or a free assembly).
    """

    origin: np.ndarray
    matrix: np.ndarray
    periodic: bool = True

    def __post_init__(self):
        origin = np.asarray(self.origin, dtype=float).reshape(2)
        matrix = np.asarray(self.matrix, dtype=float).reshape(2, 2)
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "matrix", matrix)
        if not np.all(np.isfinite(matrix)) or not np.all(np.isfinite(origin)):
            raise InputError("cell has non-finite bounds or tilt")
        if matrix[1, 0] != 0.0:
            raise InputError("cell matrix must be upper triangular (LAMMPS convention)")
        if not (matrix[0, 0] > 0 and matrix[1, 1] > 0):
            raise InputError(f"cell has zero or negative area (lx={matrix[0, 0]:g}, "
                             f"ly={matrix[1, 1]:g})")

    @classmethod
    def from_bounds(cls, xlo: float, xhi: float, ylo: float, yhi: float, xy: float = 0.0,
                    periodic: bool = True) -> "Cell":
        """Cell from LAMMPS ``xlo xhi ylo yhi`` and tilt ``xy`` (not the dump's bounding box)."""
        return cls(origin=(xlo, ylo), matrix=((xhi - xlo, xy), (0.0, yhi - ylo)),
                   periodic=periodic)

    @property
    def lx(self) -> float:
        return float(self.matrix[0, 0])

    @property
    def ly(self) -> float:
        return float(self.matrix[1, 1])

    @property
    def xy(self) -> float:
        return float(self.matrix[0, 1])

    @property
    def area(self) -> float:
        """Cell area S = lx * ly."""
        return float(self.matrix[0, 0] * self.matrix[1, 1])

    @cached_property
    def inverse(self) -> np.ndarray:
        # cached, and by the 2x2 adjugate (the area is positive: __post_init__): np.linalg.inv
        # of a 2x2 costs more (~15 us in calls) than a pass over 10^4 rows
        (a, b), (c, d) = self.matrix.tolist()
        det = a * d - b * c
        inv = np.array([[d / det, -b / det], [-c / det, a / det]])
        inv.flags.writeable = False
        return inv

    def fractional(self, x: np.ndarray) -> np.ndarray:
        """Fractional (scaled) coordinates of points ``x`` (N, 2)."""
        x = np.asarray(x, dtype=float)
        return _times(self.inverse, x.reshape(-1, 2) - self.origin).reshape(x.shape)

    def cartesian(self, s: np.ndarray) -> np.ndarray:
        """Cartesian coordinates of fractional coordinates ``s`` (N, 2)."""
        s = np.asarray(s, dtype=float)
        out = _times(self.matrix, s.reshape(-1, 2))
        out += self.origin
        return out.reshape(s.shape)

    def shift(self, n: np.ndarray) -> np.ndarray:
        """Cartesian vectors ``H n`` of integer image shifts ``n`` (M, 2)."""
        n = np.asarray(n)
        # integers to float in one pass (exact): mixed int-float ufuncs cast in buffers
        return _times(self.matrix, n.reshape(-1, 2).astype(float)).reshape(n.shape)


# Wall index -> name (WallBox, WallContacts.wall).
WALL_NAMES = ("xlo", "xhi", "ylo", "yhi")
# Contact points of one plane wall agree to round-off (LAMMPS computes each as the particle
# centre minus its distance vector to the plane); beyond this fraction of the coordinates'
# size they belong to no single wall.
WALL_LINE_TOLERANCE = 1e-9


@dataclass(frozen=True)
class WallBox:
    """Four axis-aligned walls bounding a non-periodic assembly: x = xlo, xhi; y = ylo, yhi.

    Wall index: 0 = xlo, 1 = xhi, 2 = ylo, 3 = yhi.
    """

    xlo: float
    xhi: float
    ylo: float
    yhi: float

    def __post_init__(self):
        if not (self.xhi > self.xlo and self.yhi > self.ylo):
            raise InputError(f"walls enclose zero or negative area ({self})")

    @property
    def area(self) -> float:
        return (self.xhi - self.xlo) * (self.yhi - self.ylo)

    @property
    def corners(self) -> np.ndarray:
        """Corners counter-clockwise from (xlo, ylo)."""
        return np.array([[self.xlo, self.ylo], [self.xhi, self.ylo],
                         [self.xhi, self.yhi], [self.xlo, self.yhi]])

    def project(self, wall: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Project ``points`` onto walls ``wall`` (index per point): the wall contact points."""
        wall = np.asarray(wall)
        out = np.array(points, dtype=float, copy=True)
        out[wall == 0, 0] = self.xlo
        out[wall == 1, 0] = self.xhi
        out[wall == 2, 1] = self.ylo
        out[wall == 3, 1] = self.yhi
        return out

    def affine(self, other: "WallBox", points: np.ndarray) -> np.ndarray:
        """``points`` carried from this box to ``other`` by the affine map of the boxes:
        x1 = o1 + D (x0 - o0), D = diag(B1/B0, H1/H0), o the (xlo, ylo) corner. Boundary
        vertices moved this way make (15) the box's displacement gradient D - I exactly."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        sx = (other.xhi - other.xlo) / (self.xhi - self.xlo)
        sy = (other.yhi - other.ylo) / (self.yhi - self.ylo)
        out = np.empty_like(p)
        out[:, 0] = other.xlo + sx * (p[:, 0] - self.xlo)
        out[:, 1] = other.ylo + sy * (p[:, 1] - self.ylo)
        return out

    def stretch_to(self, other: "WallBox") -> np.ndarray:
        """(B1/B0 - 1, H1/H0 - 1) from this box to ``other``, the wall box's displacement
        gradient (Kruyt & Rothenburg (1996), eq. (29), per increment). From each wall's own
        displacement, ((xhi1 - xhi0) - (xlo1 - xlo0)) / B0: the difference of two nearby
        positions is exact, whereas B1/B0 - 1 loses the digits of a small increment."""
        return np.array([((other.xhi - self.xhi) - (other.xlo - self.xlo)) / (self.xhi - self.xlo),
                         ((other.yhi - self.yhi) - (other.ylo - self.ylo)) / (self.yhi - self.ylo)])

    def affine_displacement(self, other: "WallBox", points: np.ndarray) -> np.ndarray:
        """Displacement of ``points`` carried with the box from this one to ``other``:
        u = (o1 - o0) + (D - I)(x0 - o0), D - I = diag(:meth:`stretch_to`), computed as a
        displacement (not as x1 - x0) so that it keeps its digits."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        g = self.stretch_to(other)
        out = np.empty_like(p)
        out[:, 0] = (other.xlo - self.xlo) + g[0] * (p[:, 0] - self.xlo)
        out[:, 1] = (other.ylo - self.ylo) + g[1] * (p[:, 1] - self.ylo)
        return out

    @classmethod
    def locate(cls, point: np.ndarray, wall: np.ndarray, known=None,
               names=WALL_NAMES) -> "WallBox":
        """The walls from their own contact points: wall k lies on x = const (xlo, xhi) or
        y = const (ylo, yhi) through its contact points (their mean coordinate; they must
        agree to round-off, else the contacts are not those of one plane wall normal to x
        or y). A wall with no contact takes ``known[k]`` (e.g. the position a LAMMPS deck
        exports) when given; without it its position is unknown: InputError naming it.
        ``names[k]`` names wall k in messages (e.g. with its fix ID)."""
        point = np.asarray(point, dtype=float).reshape(-1, 2)
        wall = np.asarray(wall, dtype=np.int64).reshape(-1)
        where = []
        scale = float(np.abs(point).max()) if len(point) else 0.0
        if known is not None:
            scale = max(scale, float(np.abs(np.asarray(known, dtype=float)).max()))
        for k in range(4):
            coord = point[wall == k, 0 if k < 2 else 1]
            if len(coord) == 0:
                if known is None or known[k] is None:
                    raise InputError(
                        f"wall {names[k]} has no contact in this frame, so its position is "
                        f"unknown (walls are located from their own contact points, never "
                        f"from the dump's box); dump more often, or load the assembly so "
                        f"that every wall carries a contact")
                where.append(float(known[k]))
                continue
            at = float(np.mean(coord))
            spread = float(np.abs(coord - at).max())
            if spread > WALL_LINE_TOLERANCE * max(scale, 1.0):
                axis = "x" if k < 2 else "y"
                raise InputError(
                    f"the contact points of wall {names[k]} do not lie on one line "
                    f"{axis} = const (they spread over {spread:.3g}): not a plane wall "
                    f"normal to {axis}, or the wrong fix for {WALL_NAMES[k]}")
            where.append(at)
        try:
            return cls(*where)
        except InputError:
            raise InputError(f"the walls located from their contact points enclose no area "
                             f"({', '.join(f'{n} at {v:.6g}' for n, v in zip(names, where))}): "
                             f"are xlo/xhi or ylo/yhi swapped?") from None

    def nearest_wall(self, points: np.ndarray) -> np.ndarray:
        """Index of the wall nearest each point (used to attribute contact points)."""
        p = np.asarray(points, dtype=float)
        dist = np.stack([np.abs(p[:, 0] - self.xlo), np.abs(p[:, 0] - self.xhi),
                         np.abs(p[:, 1] - self.ylo), np.abs(p[:, 1] - self.yhi)], axis=1)
        return np.argmin(dist, axis=1)


@dataclass(frozen=True)
class Contacts:
    """Particle-particle contacts. ``force`` on id1 from id2; ``branch`` = x(id1) - x(id2)."""

    id1: np.ndarray
    id2: np.ndarray
    force: np.ndarray
    branch: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "id1", np.asarray(self.id1, dtype=np.int64).reshape(-1))
        object.__setattr__(self, "id2", np.asarray(self.id2, dtype=np.int64).reshape(-1))
        object.__setattr__(self, "force", np.asarray(self.force, dtype=float).reshape(-1, 2))
        if self.branch is not None:
            object.__setattr__(self, "branch",
                               np.asarray(self.branch, dtype=float).reshape(-1, 2))
        m = len(self.id1)
        if len(self.id2) != m or len(self.force) != m or (
                self.branch is not None and len(self.branch) != m):
            raise InputError("contact arrays have different lengths")

    def __len__(self) -> int:
        return len(self.id1)

    @classmethod
    def empty(cls) -> "Contacts":
        return cls(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)))


@dataclass(frozen=True)
class WallContacts:
    """Particle-wall contacts: particle id, contact point on the wall, force on the particle,
    and (when known, e.g. from the wall fix that reported it) the wall: 0 xlo, 1 xhi, 2 ylo,
    3 yhi. Without ``wall`` each contact belongs to the wall nearest its point."""

    particle: np.ndarray
    point: np.ndarray
    force: np.ndarray
    wall: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "particle",
                           np.asarray(self.particle, dtype=np.int64).reshape(-1))
        object.__setattr__(self, "point", np.asarray(self.point, dtype=float).reshape(-1, 2))
        object.__setattr__(self, "force", np.asarray(self.force, dtype=float).reshape(-1, 2))
        if self.wall is not None:
            object.__setattr__(self, "wall", np.asarray(self.wall, dtype=np.int64).reshape(-1))
            if len(self.wall) != len(self.particle):
                raise InputError("wall contact arrays have different lengths")
            if len(self.wall) and not (self.wall.min() >= 0 and self.wall.max() <= 3):
                raise InputError("wall index of a wall contact must be 0..3 (xlo xhi ylo yhi)")
        if not (len(self.particle) == len(self.point) == len(self.force)):
            raise InputError("wall contact arrays have different lengths")

    def walls_of(self, box: "WallBox") -> np.ndarray:
        """The wall of each contact: as given, or the one of ``box`` nearest its point."""
        if self.wall is not None:
            return self.wall
        if not len(self.point):
            return np.zeros(0, np.int64)
        return box.nearest_wall(self.point)

    def __len__(self) -> int:
        return len(self.particle)


@dataclass(frozen=True)
class Snapshot:
    """One frame: cell, particles, contacts, and for walled boxes the walls and wall contacts.

    Build one directly from arrays (the API) or with :mod:`dem_strain.readers`.
    Call :meth:`validated` (readers do) to check it once; derived arrays are cached.
    """

    cell: Cell
    ids: np.ndarray
    positions: np.ndarray
    contacts: Contacts
    radii: np.ndarray | None = None
    image: np.ndarray | None = None
    walls: WallBox | None = None
    wall_contacts: WallContacts | None = None
    timestep: int = 0
    source: str | None = None
    frame: int | None = None
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "ids", np.asarray(self.ids, dtype=np.int64).reshape(-1))
        object.__setattr__(self, "positions",
                           np.asarray(self.positions, dtype=float).reshape(-1, 2))
        if self.radii is not None:
            object.__setattr__(self, "radii", np.asarray(self.radii, dtype=float).reshape(-1))
        if self.image is not None:
            object.__setattr__(self, "image", np.asarray(self.image, dtype=np.int64).reshape(-1, 2))

    # -- errors carry the location of this snapshot ---------------------------------------
    def error(self, problem: str) -> InputError:
        return InputError(problem, file=self.source, frame=self.frame, timestep=self.timestep)

    # -- basic sizes ------------------------------------------------------------------------
    @property
    def n_particles(self) -> int:
        return len(self.ids)

    @property
    def n_contacts(self) -> int:
        return len(self.contacts)

    @property
    def is_free(self) -> bool:
        """Whether this is a free assembly: neither a periodic cell nor walled."""
        return not self.cell.periodic and self.walls is None

    @property
    def area(self) -> float:
        """Area S of the assembly: the cell (periodic) or the wall box (walls). A free
        assembly (neither) has only the dump's box, which may be any size: its S is its
        network's area (``ContactNetwork.area``), which the frame results use."""
        if self.walls is not None:
            return self.walls.area
        return self.cell.area

    def with_location(self, *, source: str | None = None, frame: int | None = None) -> "Snapshot":
        return replace(self, source=source if source is not None else self.source,
                       frame=frame if frame is not None else self.frame, _cache={})

    # -- derived arrays ---------------------------------------------------------------------
    @property
    def unwrapped(self) -> np.ndarray:
        """Unwrapped positions ``x + H @ image`` (positions as given when no image flags)."""
        if self.image is None:
            return self.positions
        return self.positions + self.cell.shift(self.image)

    def index_of(self, ids: np.ndarray, what: str = "particle", *,
                 missing: str | None = None) -> np.ndarray:
        """Row index of each particle id; error naming the first unknown id: "``what`` names
        unknown particle id N (k such rows)", or with ``missing`` (ids of particles that
        should be here, e.g. "of the reference frame is missing from this frame"): "particle
        id N ``missing`` (k such particles)"."""
        ids = np.asarray(ids, dtype=np.int64)
        table = self._id_table()
        if table is not None:
            # Dense ids (LAMMPS numbers atoms 1..N): one gather, no search; none when the
            # ids are lo, lo + 1, ... in row order (tab None)
            lo, tab = table
            compiled = kernel.get()
            if compiled is not None and tab is not None and tab.dtype == np.int32:
                ids = np.ascontiguousarray(ids)
                rows = np.empty(len(ids), np.int64)
                n_bad, first = compiled.rows_of_ids(ids, lo, tab, rows)
                if n_bad:
                    raise self._unknown_id(what, missing, int(ids[first]), n_bad)
                return rows
            k = ids - lo
            if tab is None:
                bad = k < 0
                bad |= k >= self.n_particles
                if not np.any(bad):
                    return k
                rows = k
            else:
                inside = (k >= 0) & (k < len(tab))
                rows = tab[np.where(inside, k, 0)].astype(np.int64, copy=False)
                bad = ~inside | (rows < 0)
            if np.any(bad):
                first = int(ids[np.flatnonzero(bad)[0]])
                raise self._unknown_id(what, missing, first, int(bad.sum()))
            return rows
        order = self._cache.get("id_order")
        if order is None:
            order = np.argsort(self.ids, kind="stable")
            self._cache["id_order"] = order
        sorted_ids = self.ids[order]
        pos = np.searchsorted(sorted_ids, ids)
        pos_clipped = np.minimum(pos, len(sorted_ids) - 1) if len(sorted_ids) else pos
        bad = (pos >= len(sorted_ids)) | (sorted_ids[pos_clipped] != ids) if len(sorted_ids) \
            else np.ones(len(ids), bool)
        if np.any(bad):
            first = int(ids[np.flatnonzero(bad)[0]])
            raise self._unknown_id(what, missing, first, int(bad.sum()))
        return order[pos]

    def _unknown_id(self, what: str, missing: str | None, first: int, n: int) -> InputError:
        if missing is None:
            return self.error(f"{what} names unknown particle id {first} ({n} such rows)")
        return self.error(f"particle id {first} {missing} "
                          f"({n} such particle{'' if n == 1 else 's'})")

    def _id_table(self):
        """(min id, row of each id - min id or -1: int32 for the kernel, else int64) when the
        ids are unique and dense (range at most 4N + 1024), (min id, None) when they are
        min id, min id + 1, ... in row order (row = id - min id); None otherwise (index_of
        then searches the sorted ids)."""
        if "id_table" in self._cache:
            return self._cache["id_table"]
        table = None
        n = len(self.ids)
        if n:
            lo, hi = int(self.ids[0]), int(self.ids[-1])
            if hi - lo == n - 1 and np.all(np.diff(self.ids) == 1):
                self._cache["id_table"] = (lo, None)  # sorted, consecutive: unique
                return self._cache["id_table"]
            lo, hi = int(self.ids.min()), int(self.ids.max())
            compiled = kernel.get()
            if hi - lo < 4 * n + 1024 and compiled is not None and n < 2 ** 31 - 1:
                # int32 rows: the kernel's lookups read half the bytes at random
                tab = np.empty(hi - lo + 1, np.int32)
                if compiled.id_table(np.ascontiguousarray(self.ids), lo, tab):
                    table = (lo, tab)
            elif hi - lo < 4 * n + 1024:
                tab = np.full(hi - lo + 1, -1, np.int64)
                rows = np.arange(n, dtype=np.int64)
                tab[self.ids - lo] = rows
                if np.array_equal(tab[self.ids - lo], rows):  # else duplicate ids
                    table = (lo, tab)
        self._cache["id_table"] = table
        return table

    def contact_indices(self) -> tuple[np.ndarray, np.ndarray]:
        """Row indices (i1, i2) of each contact's particles."""
        cached = self._cache.get("contact_indices")
        if cached is None:
            cached = (self.index_of(self.contacts.id1, "contact"),
                      self.index_of(self.contacts.id2, "contact"))
            self._cache["contact_indices"] = cached
        return cached

    def contact_shifts(self) -> np.ndarray:
        """Integer image shift n of each contact: ``l = x2 - x1 + H n`` (positions as given).

        From the branch vector when the contacts carry one (checked against the positions),
        else the minimum image. Non-periodic cells have n = 0.
        """
        cached = self._cache.get("contact_shifts")
        if cached is not None:
            return cached
        i1, i2 = self.contact_indices()
        compiled = kernel.get()
        if compiled is not None:
            return self._contact_shifts_compiled(compiled, i1, i2)
        # np.take along axis 0: row gathers ~6x faster than fancy indexing
        sep = np.take(self.positions, i2, axis=0)
        sep -= np.take(self.positions, i1, axis=0)
        m = len(i1)
        branch = self.contacts.branch
        if not self.cell.periodic:
            shifts = np.zeros((m, 2), np.int64)
        else:
            # Column by column (the cell matrices are upper triangular): an (M, 2) @ (2, 2)
            # product is several times slower than these few passes over 10^6 rows.
            rel = sep if branch is None else sep + branch  # sep - target, target = -branch
            whole = _times(self.cell.inverse, rel)
            np.negative(whole, out=whole)
            np.rint(whole, out=whole)
            shifts = whole.astype(np.int64)
        lvec = sep
        if self.cell.periodic and m:
            lvec += _times(self.cell.matrix, whole)  # = H n exactly: whole holds integers
        self._cache["branch_vectors"] = lvec
        if branch is not None and m:
            scale = max(self.cell.lx, self.cell.ly)
            miss = lvec + branch
            np.abs(miss, out=miss)
            # a contact is bad when it misses by more than BRANCH_TOLERANCE of its size plus
            # 1e-9 of the cell: none is when nothing misses by more than that floor (in situ,
            # where LAMMPS's branch vectors are the positions' to round-off)
            if float(miss.max()) <= 1e-9 * scale:
                self._cache["contact_shifts"] = shifts
                return shifts
            err = np.maximum(miss[:, 0], miss[:, 1])
            size = np.maximum(np.abs(branch[:, 0]), np.abs(branch[:, 1]))
            bad = err > BRANCH_TOLERANCE * size + 1e-9 * scale
            if np.any(bad):
                c = int(np.flatnonzero(bad)[0])
                raise self.error(
                    f"branch vector of contact {int(self.contacts.id1[c])}-"
                    f"{int(self.contacts.id2[c])} does not match the positions (off by "
                    f"{err[c]:.3g}; {int(bad.sum())} such contacts)")
        self._cache["contact_shifts"] = shifts
        return shifts

    def _contact_shifts_compiled(self, compiled, i1: np.ndarray, i2: np.ndarray) -> np.ndarray:
        """:meth:`contact_shifts` (and the branch vectors) in one pass of the kernel: the
        same operations in the same order, so the same numbers."""
        m = len(i1)
        branch = self.contacts.branch
        shifts = np.empty((m, 2), np.int64)
        # With branch vectors in the contacts the network computes l itself (network_edges)
        # and the stress uses the branch vectors: no (M, 2) array of l to keep.
        lvec = np.empty((m, 2)) if branch is None else None
        scale = max(self.cell.lx, self.cell.ly)
        n_bad, c = compiled.contact_geometry(
            np.ascontiguousarray(self.positions, np.float64), np.ascontiguousarray(i1, np.int64),
            np.ascontiguousarray(i2, np.int64),
            b"" if branch is None else np.ascontiguousarray(branch, np.float64),
            bool(self.cell.periodic), np.ascontiguousarray(self.cell.matrix),
            np.ascontiguousarray(self.cell.inverse), shifts, np.empty(0) if lvec is None else lvec,
            BRANCH_TOLERANCE, 1e-9 * scale)
        if n_bad:
            lc = self.positions[i2[c]] - self.positions[i1[c]]
            if self.cell.periodic:
                lc = lc + _times(self.cell.matrix, shifts[c:c + 1])[0]
            err = float(np.abs(lc + branch[c]).max())
            raise self.error(
                f"branch vector of contact {int(self.contacts.id1[c])}-"
                f"{int(self.contacts.id2[c])} does not match the positions (off by "
                f"{err:.3g}; {n_bad} such contacts)")
        if lvec is not None:
            self._cache["branch_vectors"] = lvec
        self._cache["contact_shifts"] = shifts
        return shifts

    def branch_vectors(self) -> np.ndarray:
        """Contact vectors l^c from the centre of id1 to that of id2 (the paper's l), from
        the positions, the cell and the image shift: what the tessellation uses."""
        cached = self._cache.get("branch_vectors")
        if cached is None:
            i1, i2 = self.contact_indices()
            cached = np.take(self.positions, i2, axis=0)
            cached -= np.take(self.positions, i1, axis=0)
            cached += _times(self.cell.matrix, self.contact_shifts())
            self._cache["branch_vectors"] = cached
        return cached

    def contact_vectors(self) -> np.ndarray:
        """Contact vectors l for the stress sum (8): ``-branch`` when the contacts carry the
        branch vector the force law used (LAMMPS computes it from ghost atoms placed with the
        box of the force computation, which in a deforming run can be one step older than
        the box a dump prints), else :meth:`branch_vectors`."""
        if self.contacts.branch is not None:
            return -self.contacts.branch
        return self.branch_vectors()

    def wall_indices(self) -> np.ndarray:
        """Row index of the particle of each wall contact."""
        if self.wall_contacts is None:
            return np.zeros(0, np.int64)
        return self.index_of(self.wall_contacts.particle, "wall contact")

    def net_forces(self) -> np.ndarray:
        """Net contact force (particle and wall contacts) on every particle, (N, 2)."""
        i1, i2 = self.contact_indices()
        net = np.zeros((self.n_particles, 2))
        np.add.at(net, i1, self.contacts.force)
        np.add.at(net, i2, -self.contacts.force)
        if self.wall_contacts is not None and len(self.wall_contacts):
            np.add.at(net, self.wall_indices(), self.wall_contacts.force)
        return net

    # -- validation -------------------------------------------------------------------------
    def validated(self, like: "Snapshot | None" = None) -> "Snapshot":
        """Check the snapshot once; raise :class:`InputError` naming the problem.

        ``like``: an earlier validated snapshot (a trajectory's frame before). Where this
        one has its particle ids (and its contacts' id pairs, row for row), what depends
        on those alone is taken over instead of computed again: the id table, the
        contacts' rows and, when no two contacts there joined the same pair of particles,
        that verdict (then no image shift can make two contacts duplicates). The same
        checks, the same result."""
        if self.n_particles == 0:
            raise self.error("no particles")
        if like is not None and like is not self:
            self._take_over_ids(like)
        # arrays found finite already (a LAMMPS runner frame checks them as it is built)
        finite = self._cache.get("finite", ())
        if "positions" not in finite and not _all_finite(self.positions):
            raise self.error("particle positions contain NaN or infinite values")
        if self.radii is not None:
            if len(self.radii) != self.n_particles:
                raise self.error("radii and positions have different lengths")
            if "radii" not in finite and not _all_finite(self.radii):
                raise self.error("radii contain NaN or infinite values")
        if self.image is not None and len(self.image) != self.n_particles:
            raise self.error("image flags and positions have different lengths")
        if self._id_table() is None and len(np.unique(self.ids)) != self.n_particles:
            vals, counts = np.unique(self.ids, return_counts=True)
            raise self.error(f"duplicate particle id {int(vals[counts > 1][0])} "
                             f"({int((counts > 1).sum())} ids repeated)")
        c = self.contacts
        if "force" not in finite and not _all_finite(c.force):
            raise self.error("contact forces contain NaN or infinite values")
        if (c.branch is not None and "branch" not in finite
                and not _all_finite(c.branch)):
            raise self.error("contact branch vectors contain NaN or infinite values")
        if not self._cache.get("canonical_contacts"):  # canonical: id1 < id2 everywhere
            self_contact = c.id1 == c.id2
            if np.any(self_contact):
                raise self.error(f"contact of particle {int(c.id1[self_contact][0])} with itself")
        self.contact_indices()
        self.contact_shifts()
        self._check_duplicate_contacts()
        if self.walls is not None and self.cell.periodic:
            raise self.error("walls given for a periodic cell")
        if self.wall_contacts is not None:
            if self.walls is None:
                raise self.error("wall contacts given without walls")
            w = self.wall_contacts
            if not (_all_finite(w.point) and _all_finite(w.force)):
                raise self.error("wall contacts contain NaN or infinite values")
            self.wall_indices()
        return self

    def _take_over_ids(self, like: "Snapshot") -> None:
        """:meth:`validated`'s ``like``: the id table, contact rows and unique-pairs verdict
        of ``like`` where they hold here (the same ids; the same id pairs, row for row)."""
        old, cache = like._cache, self._cache
        if "id_table" not in old or "id_table" in cache or not kernel.equal_integers(
                like.ids, self.ids):
            return
        cache["id_table"] = old["id_table"]
        a, b = like.contacts, self.contacts
        if ("contact_indices" in old and "contact_indices" not in cache
                and kernel.equal_integers(a.id1, b.id1)
                and kernel.equal_integers(a.id2, b.id2)):
            cache["contact_indices"] = old["contact_indices"]
            if old.get("pairs_unique"):
                cache["pairs_unique"] = True

    def _check_duplicate_contacts(self) -> None:
        if (self.n_contacts < 2 or self._cache.get("canonical_contacts")
                or self._cache.get("pairs_unique")):
            # (a LAMMPS runner frame says so when its sort found them canonical; a frame
            # with the pairs of one in which no pair repeats has none whatever its shifts)
            return
        # Contacts in canonical order (id1 < id2, rows sorted by (id1, id2) without a
        # repeat, as the LAMMPS runner's frames and our dumps are) name every pair once
        id1, id2 = self.contacts.id1, self.contacts.id2
        # (the first rows first: most lists in no such order show it there, at no pass)
        k = min(len(id1), 64)
        if (np.all(id1[1:k] >= id1[:k - 1]) and np.all(id1[:k] < id2[:k])
                and np.all(id1[1:] >= id1[:-1]) and np.all(id1 < id2)):
            same = id1[1:] == id1[:-1]
            if not np.any(same & (id2[1:] <= id2[:-1])):
                self._cache["pairs_unique"] = True
                return
        i1, i2 = self.contact_indices()
        n = self.contact_shifts()
        compiled = kernel.get()
        repeats = np.ones(1, np.uint8)
        if compiled is not None and not compiled.has_duplicate_contacts(
                np.ascontiguousarray(i1, np.int64), np.ascontiguousarray(i2, np.int64),
                np.ascontiguousarray(n, np.int64), self.n_particles, repeats):
            # none (the kernel buckets the keys by row); else the error below
            if not repeats[0]:
                self._cache["pairs_unique"] = True
            return
        lo = np.minimum(i1, i2)
        hi = np.maximum(i1, i2)
        forward = i1 <= i2
        # Fast check: one int64 key per contact (pair and oriented shift), sorted.
        nx = np.where(forward, n[:, 0], -n[:, 0])
        ny = np.where(forward, n[:, 1], -n[:, 1])
        xmin, ymin = int(nx.min()), int(ny.min())
        spanx, spany = int(nx.max()) - xmin + 1, int(ny.max()) - ymin + 1
        npart = self.n_particles
        if float(npart) ** 2 * spanx * spany < 2.0 ** 62:
            key1 = lo * npart
            key1 += hi
            key1 *= spanx
            key1 += nx - xmin
            key1 *= spany
            key1 += ny - ymin
            key1.sort()
            if not np.any(key1[1:] == key1[:-1]):
                return
        key = np.column_stack([lo, hi, nx, ny])
        uniq, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        if len(uniq) != len(key):
            dup = np.flatnonzero(counts[inverse.reshape(-1)] > 1)
            a, b = int(self.contacts.id1[dup[0]]), int(self.contacts.id2[dup[0]])
            raise self.error(f"duplicate contact between particles {a} and {b} "
                             f"({len(key) - len(uniq)} duplicate rows; list each pair once)")


# ---------------------------------------------------------------------------------------------
# LAMMPS cell conventions between two snapshots
# ---------------------------------------------------------------------------------------------

# Without image flags, a tilt change of more than this fraction of the cell between two
# frames is less than twice as far from a box flip the other way (1 - it): ambiguous.
FLIP_AMBIGUOUS = 1.0 / 3.0


def _warn_if_flip_ambiguous(reference: Snapshot, current: Snapshot, change: float) -> None:
    """Warn when the tilt change ``change`` (in cell lengths, after any flip continue_cell
    took) is too large to tell from a flip without image flags."""
    if abs(change) <= FLIP_AMBIGUOUS:
        return
    # the located one-line form of the snapshot's errors
    warnings.warn(str(current.error(
        f"the cell's tilt xy changed by {change:+.3f} of its length lx since timestep "
        f"{reference.timestep}; without image flags a LAMMPS box flip cannot be told from a "
        f"tilt change of {change - np.sign(change):+.3f}, so this increment may be wrong. "
        f"Dump image flags (ix iy) or frames closer together")), DemStrainWarning, stacklevel=3)


def continue_cell(reference: Snapshot, current: Snapshot) -> Snapshot:
    """``current`` with its cell re-expressed to continue the reference cell across box flips.

    LAMMPS flips a tilted box (xy -> xy -+ lx) once the tilt passes half a cell, and rewrites
    image flags so that unwrapped positions stay continuous (measured: tests/test_bad_input.py).
    The lattice of images is unchanged, only its description jumps, so we handle it: xy is
    shifted by the whole cell lengths k lx that make it continuous and image flags are
    re-expressed (ix -> ix - k iy), leaving every unwrapped position as it was. k comes from
    the affine fit of the unwrapped positions when both snapshots have image flags (right for
    any number of flips, and 0 with ``flip no``); without them, a jump of xy by more than lx/2
    between two tilts that are both within half a cell is taken as one flip, and a tilt
    change (after it) of more than lx/3, less than twice as far from the other choice, is
    warned about (:class:`~dem_strain.errors.DemStrainWarning`).
    """
    c0, c1 = reference.cell, current.cell
    if not (c0.periodic and c1.periodic) or (c0.xy == 0.0 and c1.xy == 0.0):
        return current
    lx = c1.lx
    if reference.image is not None and current.image is not None:
        # k needs xy to within lx/2 only: a strided sample of a few thousand particles will do
        r0 = np.arange(0, reference.n_particles, max(1, reference.n_particles // 4096))
        sample = np.take(reference.ids, r0)
        if (current.n_particles == reference.n_particles
                and np.array_equal(np.take(current.ids, r0), sample)):
            r1 = r0  # the same rows (a trajectory's frames mostly: no id lookups)
        else:
            try:
                r1 = current.index_of(sample)
            except InputError:
                return current  # particles missing: Increment.compute names them
        if len(r0) < 3:
            return current
        # the first row of the affine fit b = F a (centred unwrapped positions), from its
        # 2x2 normal equations: xy of the current cell continued is (F H0)_xy
        compiled = kernel.get()
        if compiled is not None:  # the sums in one pass (the same to round-off)
            sxx, sxy, syy, rx, ry = compiled.tilt_fit_sums(
                np.ascontiguousarray(reference.positions, np.float64),
                np.ascontiguousarray(reference.image, np.int64),
                np.ascontiguousarray(c0.matrix), r0,
                np.ascontiguousarray(current.positions, np.float64),
                np.ascontiguousarray(current.image, np.int64),
                np.ascontiguousarray(c1.matrix), np.ascontiguousarray(r1, np.int64))
            det = sxx * syy - sxy * sxy
        if compiled is None or not det > 1e-12 * sxx * syy:
            a = np.take(reference.positions, r0, axis=0)
            a += c0.shift(np.take(reference.image, r0, axis=0))
            b = np.take(current.positions, r1, axis=0)[:, 0]
            b += c1.shift(np.take(current.image, r1, axis=0))[:, 0]
            ax, ay, bx = a[:, 0], a[:, 1], b
            ax -= ax.mean()
            ay -= ay.mean()
            bx -= bx.mean()
            sxx, sxy, syy = float(ax @ ax), float(ax @ ay), float(ay @ ay)
            rx, ry = float(ax @ bx), float(ay @ bx)
            det = sxx * syy - sxy * sxy
        if det > 1e-12 * sxx * syy:
            f00, f01 = (rx * syy - ry * sxy) / det, (ry * sxx - rx * sxy) / det
        else:  # the sample lies on a line: the least-squares fit of least norm
            (f00, f01), *_ = np.linalg.lstsq(np.column_stack([ax, ay]), bx, rcond=None)
        xy_expected = f00 * c0.matrix[0, 1] + f01 * c0.matrix[1, 1]
    else:
        half = 0.5 * lx * (1 + 1e-9)
        if abs(c0.xy) > half or abs(c1.xy) > half:
            return current  # a tilt past half a cell: a box LAMMPS does not flip
        xy_expected = c0.xy
    k = int(np.rint((xy_expected - c1.xy) / lx))
    if reference.image is None or current.image is None:
        _warn_if_flip_ambiguous(reference, current, (c1.xy + k * lx - c0.xy) / lx)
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


__all__ = ["Cell", "Contacts", "Snapshot", "WallBox", "WallContacts", "continue_cell"]
