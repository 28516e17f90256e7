"""Frames from the raw arrays LAMMPS gives: one extracted state and its checks. numpy only.

:func:`build_frame` turns the per-rank arrays of :meth:`LammpsRun._raw_local
<dem_strain.protocols.runner.LammpsRun._raw_local>` (ids, positions, radii, packed image
flags, the property/local and pair/local rows, the wall fixes' rows) and the frame's global
part (box, pressure, kinetic energy) into a :class:`Frame`, independent of the rank layout:
atoms sorted by id, contacts in canonical order (:func:`canonical_contacts`).
:func:`blowup_reason` says why a frame cannot be analysed. The runner calls them in the
LAMMPS callback; the analysis worker (:mod:`dem_strain.protocols.worker`) in its own
process, which therefore needs neither LAMMPS nor the runner.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from .. import kernel
from ..snapshot import (BRANCH_TOLERANCE, WALL_NAMES, Cell, Contacts, Snapshot, WallBox,
                        WallContacts)

# Image flags: 32-bit imageint packs 3 x 10 bits, each offset by 512 (LAMMPS lmptype.h).
_IMGBITS, _IMGMASK, _IMGMAX = 10, 1023, 512


@dataclass
class Frame:
    """One extracted state: the snapshot and LAMMPS's own view of it.

    ``pressure`` is LAMMPS's virial pressure tensor (pxx, pyy, pxy) of ``compute pressure
    NULL virial``, compression positive; the tension-positive stress is ``-pressure``. It
    holds the pair (and bond) virial; granular wall forces are not in it. ``natoms`` is the
    global atom count.
    """

    snapshot: Snapshot
    pressure: np.ndarray
    natoms: int
    kinetic_energy: float = math.nan
    atom_types: np.ndarray | None = None
    bounds: tuple[float, float, float, float, float] | None = None  # xlo xhi ylo yhi xy, raw
    wall_fixes: tuple[str, ...] = ()  # IDs of the wall fixes of walls xlo xhi ylo yhi

    @property
    def timestep(self) -> int:
        return self.snapshot.timestep

    @property
    def stress(self) -> np.ndarray:
        """LAMMPS virial stress, tension positive, as a 2x2 tensor."""
        pxx, pyy, pxy = self.pressure
        return -np.array([[pxx, pxy], [pxy, pyy]])


def concat_parts(parts: Sequence[Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """The per-rank raw arrays of :meth:`LammpsRun._raw_local` joined rank after rank."""
    if len(parts) == 1:
        return dict(parts[0])
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def build_frame(raw: Mapping[str, np.ndarray], meta: Mapping, *,
                geometry_only: bool = False, like: Frame | None = None) -> Frame:
    """A :class:`Frame` from the raw arrays LAMMPS gave (all ranks joined) and the global
    part of the frame: atoms sorted by id, contacts oriented id1 < id2 and sorted, image
    flags unpacked. Independent of the rank layout, so 1 and N ranks give the same frame.
    Every array of the frame is new (the gathers copy), so ``raw`` may hold views into
    LAMMPS memory.

    ``geometry_only``: the frame before pair/local has run (``raw`` without "forces"): the
    contacts' pairs in the same order, zero forces and no branch vectors, so the snapshot's
    image shifts are the minimum image. What ``Trajectory.begin`` needs, and no more.

    ``like``: the frame before (the runner's previous frame). When its property/local pairs
    were these, row for row (no neighbour list rebuilt, no contact made or broken), its
    contacts' order is taken over and only the forces are put in it (``frame_forces``, as
    :func:`complete_frame`): the same arrays to the bit, without the sort."""
    atoms = _frame_atoms(raw)
    if atoms is not None:  # ids lo .. lo + N - 1: one pass of the kernel
        lo, ids, x, radius, types, unpacked = atoms
        dense = True
    else:
        ids = np.asarray(raw["id"], dtype=np.int64)
        order, dense = _id_order(ids)
        ids = np.take(ids, order)
        x = np.take(np.asarray(raw["x"], dtype=float), order, axis=0)
        radius = np.take(np.asarray(raw["radius"], dtype=float), order)
        types = np.take(np.asarray(raw["type"], dtype=np.int64), order)
        img = np.take(np.asarray(raw["image"], dtype=np.int64), order)
        lo = int(ids[0]) if dense else 0
        unpacked = None
    xlo, xhi, ylo, yhi, xy = meta["bounds"]
    periodic = meta["periodic"]
    cell = Cell.from_bounds(xlo, xhi, ylo, yhi, xy, periodic=periodic)
    ordered = (_order_like(like, raw, lo, len(ids)) if dense and not geometry_only
               and like is not None else None)
    fused = None
    if ordered is not None:
        contacts, rows, pairs, order = ordered
        canonical, geometry = True, None
    else:
        fused = _frame_contacts_geometry(raw["pairs"], raw["forces"], lo, x, radius,
                                         cell) if dense and not geometry_only else None
    if ordered is not None:
        pass
    elif fused is not None:
        contacts, rows, canonical, geometry, (pairs, order) = fused
    elif geometry_only:
        geometry = None
        pairs = np.ascontiguousarray(raw["pairs"], dtype=np.float64).reshape(-1, 2)
        order = np.empty(len(pairs), np.int64)
        contacts, rows, canonical = _frame_contacts(pairs, None, lo, len(ids) if dense else 0,
                                                    order)
    else:
        geometry = None
        contacts, rows, canonical = _frame_contacts(raw["pairs"], raw["forces"], lo,
                                                    len(ids) if dense else 0)
    walls = wall_contacts = None
    if meta.get("walls") is not None:
        w = [np.asarray(raw[f"wall{i}"], dtype=float).reshape(-1, 5)
             for i in range(meta["n_walls"])]
        wall = np.concatenate(w) if w else np.zeros((0, 5))
        index = np.concatenate([np.full(len(a), i) for i, a in enumerate(w)]
                               or [np.zeros(0)]).astype(np.int64)
        wo = np.lexsort((index, wall[:, 0]))
        wall, index = wall[wo], index[wo]
        wall_contacts = WallContacts(wall[:, 0].astype(np.int64), wall[:, 3:5], wall[:, 1:3],
                                     index)
        # located from the contact points, as from the dumps (the deck's wall variables
        # only for a wall without contact), so in situ and dumps agree bit for bit
        fixes = meta.get("wall_fixes") or WALL_NAMES
        walls = WallBox.locate(wall[:, 3:5], index, known=meta["walls"],
                               names=[f"{n} (fix {f})" for n, f in zip(WALL_NAMES, fixes)])
    image = None
    if periodic:
        image = unpacked if unpacked is not None else np.column_stack(
            [(img & _IMGMASK) - _IMGMAX, ((img >> _IMGBITS) & _IMGMASK) - _IMGMAX])
    snap = Snapshot(cell, ids, x, contacts, radii=radius, image=image, walls=walls,
                    wall_contacts=wall_contacts, timestep=int(meta["timestep"]))
    # What this frame is by construction, so that Snapshot.validated() need not find it
    # out again (each entry is what the snapshot's own lookup would compute; a frame from
    # a dump has none of them and gets every search): the ids are the sorted permutation of
    # lo .. lo + N - 1 (LAMMPS atom ids, checked by _id_order), so row = id - lo; the
    # contacts' rows are their ids - lo (checked in range by the kernel); and the contacts
    # are canonical, id1 < id2 and no pair twice (the kernel's sort checked it).
    if dense:
        snap._cache["id_table"] = (lo, None)
        if rows is not None:
            snap._cache["contact_indices"] = rows
            if geometry is not None:
                snap._cache.update(geometry)
            else:
                _frame_geometry(snap)
    if canonical:
        snap._cache["canonical_contacts"] = True
        if (geometry_only or ordered is not None or fused is not None) and rows is not None \
                and order[:1].size and order[0] >= 0:
            # for complete_frame, and for the next frame (build_frame's like)
            snap._cache["pair_rows"] = (pairs, order)
    return Frame(snap, np.array(meta["pressure"], dtype=float), int(meta["natoms"]),
                 float(meta["kinetic_energy"]), types, tuple(meta["bounds"]),
                 tuple(meta.get("wall_fixes") or ()))


def complete_frame(geometry: Frame, forces: np.ndarray) -> Frame | None:
    """The frame :func:`build_frame` makes of the raw arrays with pair/local's ``forces``
    (M, 6), from the frame it made without them (``geometry_only``): the same arrays to the
    bit, the atoms and the contacts' order taken over, the forces and branch vectors put
    in that order by the compiled kernel (``frame_forces``: the operations of the sort),
    the contacts' geometry checked as :func:`build_frame` checks it. None where the
    geometry frame's contacts were not ordered by the kernel (no kernel, ids not lo .. lo +
    N - 1, a pair twice: then :func:`build_frame` makes the frame)."""
    snap = geometry.snapshot
    contacts = _contacts_in_order(snap, forces)
    if contacts is None:
        return None
    full = Snapshot(snap.cell, snap.ids, snap.positions, contacts, radii=snap.radii,
                    image=snap.image, walls=snap.walls, wall_contacts=snap.wall_contacts,
                    timestep=snap.timestep)
    for key in ("id_table", "contact_indices", "canonical_contacts"):
        full._cache[key] = snap._cache[key]
    _frame_geometry(full)
    return Frame(full, geometry.pressure, geometry.natoms, geometry.kinetic_energy,
                 geometry.atom_types, geometry.bounds, geometry.wall_fixes)


def blowup_reason(frame: Frame, max_overlap: float, kn: float | None) -> str | None:
    """Why ``frame`` counts as blown up (None if it does not): non-finite positions or
    forces, an overlap beyond ``max_overlap`` of the smaller radius, or a kinetic energy
    beyond the elastic energy of every disk overlapping by that much (needs ``kn``)."""
    snap = frame.snapshot
    c = snap.contacts
    finite = snap._cache.get("finite", ())  # found finite as the frame was built
    if "positions" not in finite and not np.all(np.isfinite(snap.positions)):
        return "non-finite positions"
    if len(c) and "force" not in finite and not np.all(np.isfinite(c.force)):
        return "non-finite contact forces"
    if len(c) and snap.radii is not None and c.branch is not None:
        worst = snap._cache.get("max_overlap")
        if worst is None:
            # the snapshot's dense id table (LAMMPS ids are 1..N): a gather, no search;
            # the analysis reuses the cached indices
            i1, i2 = snap.contact_indices()
            worst = _max_overlap(snap.radii, i1, i2, c.branch)
        if worst > max_overlap:
            return f"overlap {worst:.3g} of the smaller radius (limit {max_overlap:g})"
    ke = frame.kinetic_energy
    if math.isfinite(ke) and snap.radii is not None and kn is not None and snap.n_particles:
        # kinetic energy beyond the elastic energy of every disk overlapping by the limit
        limit = 0.5 * kn * (max_overlap * float(snap.radii.min())) ** 2
        if ke > limit * snap.n_particles:
            return (f"kinetic energy {ke:.3g} exceeds the elastic energy of all disks "
                    f"overlapping by {max_overlap:g} radii ({limit * snap.n_particles:.3g})")
    return None


def _frame_atoms(raw: Mapping[str, np.ndarray]):
    """The atom part of :func:`build_frame` by the compiled kernel (``frame_atoms``) when
    the ids are lo .. lo + N - 1, each once: (lo, ids, x, radius, types, image flags
    unpacked), the same arrays as the numpy path. Reads LAMMPS's (N, 2) view of its (nmax,
    3) positions in place, through a flat view that ends at the last y (no byte beyond the
    view's own). None without the kernel, for other ids or layouts (the numpy path)."""
    compiled = kernel.get()
    if compiled is None:
        return None
    ids, x, radius = np.asarray(raw["id"]), np.asarray(raw["x"]), np.asarray(raw["radius"])
    types, image = np.asarray(raw["type"]), np.asarray(raw["image"])
    n = len(ids)
    ints = (ids, types, image)
    if not (n and x.shape == (n, 2) and x.dtype == np.float64 and x.strides[1] == 8
            and x.strides[0] % 8 == 0 and x.strides[0] >= 16 and radius.shape == (n,)
            and radius.dtype == np.float64
            and all(a.shape == (n,) and a.dtype.kind == "i" and a.dtype.itemsize in (4, 8)
                    for a in ints)):
        return None
    stride = x.strides[0] // 8
    flat = np.lib.stride_tricks.as_strided(x, shape=((n - 1) * stride + 2,), strides=(8,),
                                           writeable=False)
    out_ids, out_types = np.empty(n, np.int64), np.empty(n, np.int64)
    out_x, out_radius, out_image = np.empty((n, 2)), np.empty(n), np.empty((n, 2), np.int64)
    ids, types, image = (np.ascontiguousarray(a) for a in ints)
    lo = compiled.frame_atoms(ids, ids.itemsize, flat, stride,
                              np.ascontiguousarray(radius), types, types.itemsize, image,
                              image.itemsize, out_ids, out_x, out_radius, out_types, out_image)
    if lo is None:
        return None
    return lo, out_ids, out_x, out_radius, out_types, out_image


def _order_like(like: Frame, raw: Mapping[str, np.ndarray], lo: int, n: int):
    """(contacts, rows, pairs, order) of the frame ``raw`` in the contact order of the
    frame before, ``like``, when its pairs were ``raw``'s row for row (and its atoms the ids
    lo .. lo + n - 1): the ids and rows taken over, the forces and branch vectors put in
    that order by the kernel (``frame_forces``, the sort's operations). None otherwise."""
    prev = like.snapshot
    ordered = prev._cache.get("pair_rows")
    rows = prev._cache.get("contact_indices")
    if (ordered is None or rows is None or prev._cache.get("id_table") != (lo, None)
            or prev.n_particles != n):
        return None
    pairs, order = ordered
    new = np.asarray(raw["pairs"]).reshape(-1, 2)
    if new.shape != pairs.shape or not _same_pairs(new, pairs):
        return None
    contacts = _contacts_in_order(prev, raw["forces"])
    return None if contacts is None else (contacts, rows, pairs, order)


def _same_pairs(new: np.ndarray, old: np.ndarray) -> bool:
    """``np.array_equal`` of two frames' pairs (ids as LAMMPS's doubles): one memcmp of
    the kernel when both are contiguous float64 (~100 us less at 3x10^4 pairs). The same
    answer: the bytes of two doubles differ where their values do, but for NaN (no frame
    with a NaN id gets an order to take over: the kernel's sort refuses it) and -0.0 (not
    an id)."""
    compiled = kernel.get()
    if (compiled is not None and new.dtype == old.dtype == np.float64
            and new.flags.c_contiguous and old.flags.c_contiguous):
        return compiled.same_bytes(new, old)
    return bool(np.array_equal(new, old))


def _contacts_in_order(snap: Snapshot, forces: np.ndarray) -> Contacts | None:
    """The contacts of ``snap``, whose order the kernel's sort gave (its ``pair_rows``:
    the pairs and each contact's input row), with pair/local's ``forces`` (M, 6) put in
    that order by the kernel (``frame_forces``, the sort's operations). None without the
    kernel, without that order, or when the rows do not match."""
    compiled = kernel.get()
    ordered = snap._cache.get("pair_rows")
    forces = np.ascontiguousarray(forces, dtype=np.float64).reshape(-1, 6)
    if compiled is None or ordered is None or len(forces) != len(ordered[1]):
        return None
    pairs, order = ordered
    m = len(order)
    force, branch = np.empty((m, 2)), np.empty((m, 2))
    compiled.frame_forces(pairs, forces, order, force, branch)
    c = snap.contacts
    return Contacts(c.id1, c.id2, force, branch)


def _frame_contacts_geometry(pairs: np.ndarray, forces: np.ndarray, lo: int, x: np.ndarray,
                             radius: np.ndarray, cell: Cell):
    """:func:`_frame_contacts` and :func:`_frame_geometry` in one call of the compiled
    kernel, for atoms that are the ids lo .. lo + N - 1 in row order (``x`` and ``radius``
    sorted by id): the contacts, their rows, whether they are canonical, the snapshot
    cache entries of :func:`_frame_geometry`, the same numbers, and (the pairs, the sort's
    order: the input row of each contact) for the next frame. None without the kernel or
    where it declines (an id outside the atoms' range, a pair twice with a non-finite
    branch): the caller takes the two-step path, which names the problem."""
    compiled = kernel.get()
    raw_pairs = pairs
    pairs = np.ascontiguousarray(pairs, dtype=np.float64).reshape(-1, 2)
    forces = np.ascontiguousarray(forces, dtype=np.float64).reshape(-1, 6)
    if compiled is None or len(pairs) != len(forces) or not len(x):
        return None
    m = len(pairs)
    id1, id2, rows1, rows2, order = (np.empty(m, np.int64) for _ in range(5))
    force, branch = np.empty((m, 2)), np.empty((m, 2))
    shifts = np.empty((m, 2), np.int64)
    status, flags, bad, _, worst = compiled.frame_contacts_geometry(
        pairs, forces, lo, np.ascontiguousarray(x, np.float64),
        b"" if radius is None else np.ascontiguousarray(radius, np.float64),
        bool(cell.periodic), np.ascontiguousarray(cell.matrix),
        np.ascontiguousarray(cell.inverse), BRANCH_TOLERANCE, 1e-9 * max(cell.lx, cell.ly),
        id1, id2, force, branch, rows1, rows2, shifts, order)
    if status:
        return None
    cache = {"finite": tuple(name for bit, name in ((16, "positions"), (32, "radii"),
                                                     (64, "force"), (128, "branch"))
                             if flags & bit)}
    if not bad:  # else Snapshot.contact_shifts finds the bad branch vector and names it
        cache["contact_shifts"] = shifts
    if radius is not None and m:
        cache["max_overlap"] = worst
    # the pairs copied: raw may hold views into LAMMPS memory, which the next step rewrites
    return (Contacts(id1, id2, force, branch), (rows1, rows2), bool(flags & 2), cache,
            (pairs.copy() if np.shares_memory(pairs, raw_pairs) else pairs, order))


def _frame_geometry(snap: Snapshot) -> None:
    """What validated() and blowup_reason() compute on the contacts, in one pass of the
    compiled kernel while the frame's arrays are in cache, put in the snapshot's cache:
    the image shifts (those of Snapshot.contact_shifts, the same numbers; left to it when a
    branch vector is bad, so that it names the contact), the
    largest overlap, and which arrays are finite. Nothing without the kernel."""
    compiled = kernel.get()
    c = snap.contacts
    if compiled is None or c.branch is None:
        return
    i1, i2 = snap._cache["contact_indices"]
    m = len(i1)
    shifts = np.empty((m, 2), np.int64)
    cell = snap.cell
    bad, _, worst, flags = compiled.frame_geometry(
        np.ascontiguousarray(snap.positions, np.float64),
        b"" if snap.radii is None else np.ascontiguousarray(snap.radii, np.float64),
        i1, i2, np.ascontiguousarray(c.branch, np.float64),
        np.ascontiguousarray(c.force, np.float64), bool(cell.periodic),
        np.ascontiguousarray(cell.matrix), np.ascontiguousarray(cell.inverse), shifts,
        np.empty(0), BRANCH_TOLERANCE, 1e-9 * max(cell.lx, cell.ly))
    if not bad:  # (no contact vectors kept: the contacts carry the branch vectors)
        snap._cache["contact_shifts"] = shifts
    if snap.radii is not None and m:
        snap._cache["max_overlap"] = worst
    snap._cache["finite"] = tuple(name for bit, name in ((1, "positions"), (2, "radii"),
                                                          (4, "force"), (8, "branch"))
                                  if flags & bit)


def _max_overlap(radii: np.ndarray, i1: np.ndarray, i2: np.ndarray,
                 branch: np.ndarray) -> float:
    """max over the contacts of (r1 + r2 - |branch|) / min(r1, r2) (NaN if any is): one
    pass of the compiled kernel, else numpy, the same operations."""
    compiled = kernel.get()
    if compiled is not None:
        return compiled.max_overlap(np.ascontiguousarray(radii, np.float64),
                                    np.ascontiguousarray(i1, np.int64),
                                    np.ascontiguousarray(i2, np.int64),
                                    np.ascontiguousarray(branch, np.float64))
    r1, r2 = np.take(radii, i1), np.take(radii, i2)
    bx, by = branch[:, 0], branch[:, 1]
    dist = bx * bx
    dist += by * by
    np.sqrt(dist, out=dist)  # |branch|; hypot's care for overflow costs 10x here
    ratio = r1 + r2
    ratio -= dist
    ratio /= np.minimum(r1, r2)
    return float(ratio.max())


def id_order(ids: np.ndarray) -> np.ndarray:
    """The permutation sorting ``ids`` (stable). LAMMPS numbers atoms 1..N: then one
    scatter does it, else an argsort."""
    return _id_order(ids)[0]


def _id_order(ids: np.ndarray) -> tuple[np.ndarray, bool]:
    """:func:`id_order` and whether ``ids`` are lo .. lo + n - 1, each once."""
    n = len(ids)
    if n:
        lo = int(ids.min())
        if int(ids.max()) - lo + 1 == n:
            # zeros, not empty: with an id twice some other id is missing and its slot is
            # never written; 0 points at an atom whose id cannot be the missing one
            order = np.zeros(n, np.int64)
            order[ids - lo] = np.arange(n, dtype=np.int64)
            if np.array_equal(ids[order], np.arange(lo, lo + n, dtype=np.int64)):
                return order, True  # every id once: this is the sorted order
    return np.argsort(ids, kind="stable"), False


def _frame_contacts(pairs: np.ndarray, forces: np.ndarray, lo: int, n: int,
                    order: np.ndarray | None = None
                    ) -> tuple[Contacts, tuple[np.ndarray, np.ndarray] | None, bool]:
    """:func:`canonical_contacts` by the compiled kernel where it applies (one counting
    sort and one pass instead of ~25 numpy calls), with what it learnt on the way: the
    contacts' rows (id - lo, when every id lies in lo .. lo + n - 1; else None) and
    whether the contacts are canonical (id1 < id2, no pair twice). Without the kernel, or
    where it declines (ids beyond its range, see ``frame_contacts``): the numpy path.
    ``order`` (int64, M): set to the input row of each contact by the kernel; -1 first on
    the numpy path. ``forces`` None: the pairs alone, zero forces and branch vectors (the
    kernel reads and writes none), no branch vectors."""
    compiled = kernel.get()
    pairs = np.ascontiguousarray(pairs, dtype=np.float64).reshape(-1, 2)
    m = len(pairs)
    pairs_only = forces is None
    if not pairs_only:
        forces = np.ascontiguousarray(forces, dtype=np.float64).reshape(-1, 6)
    if compiled is not None and (pairs_only or m == len(forces)):
        id1, id2, rows1, rows2 = (np.empty(m, np.int64) for _ in range(4))
        more = () if order is None else (order,)
        if pairs_only:  # zero forces (pages never written stay unmapped), no branch
            force, branch = np.zeros((m, 2)), None
            status, flags = compiled.frame_contacts(pairs, b"", lo, n, id1, id2, _NOTHING,
                                                    _NOTHING, rows1, rows2, *more)
        else:
            force, branch = np.empty((m, 2)), np.empty((m, 2))
            status, flags = compiled.frame_contacts(pairs, forces, lo, n, id1, id2, force,
                                                    branch, rows1, rows2, *more)
        if status == 0:
            return (Contacts(id1, id2, force, branch),
                    (rows1, rows2) if flags & 1 else None, bool(flags & 2))
    if pairs_only:
        forces = np.zeros((m, 6))
    contacts, rows, canonical = _numpy_contacts(pairs, forces, order)
    if pairs_only:
        contacts = Contacts(contacts.id1, contacts.id2, contacts.force)
    return contacts, rows, canonical


_NOTHING = np.empty(0)  # an empty writable buffer: the kernel's outputs not asked for


def _numpy_contacts(pairs, forces, order):
    if order is not None and len(order):
        order[0] = -1
    return canonical_contacts(pairs, forces), None, False


def canonical_contacts(pairs: np.ndarray, forces: np.ndarray) -> Contacts:
    """Contacts from property/local rows id1 id2 and pair/local rows fnx fny ftx fty dx dy,
    oriented id1 < id2 and sorted.

    Which particle LAMMPS lists first depends on neighbour-list order and, across ranks, on
    a tag-parity rule; flipping (force and branch change sign) makes serial and MPI runs
    give the same arrays.
    """
    pairs = np.asarray(pairs, dtype=float).reshape(-1, 2)
    forces = np.asarray(forces, dtype=float).reshape(-1, 6)
    if len(pairs) == 0:
        return Contacts(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)),
                        np.zeros((0, 2)))
    a = pairs[:, 0].astype(np.int64)  # ids come as float64, exact integers
    b = pairs[:, 1].astype(np.int64)
    flip = a > b
    id1, id2 = np.minimum(a, b), np.maximum(a, b)
    # one int64 key. A stable sort (timsort) is ~10x faster than the default here: the rows
    # come in neighbour-list order, long runs of it already sorted. Pairs seen through two
    # images (tiny cells) tie: then sort by the branch too, so the order never depends on
    # the rank layout
    key = id1 * (int(id2.max()) + 1)
    key += id2
    order = np.argsort(key, kind="stable")
    ks = np.take(key, order)
    if np.any(ks[1:] == ks[:-1]):
        branch = forces[:, 4:6] * np.where(flip, -1.0, 1.0)[:, None]
        order = np.lexsort((branch[:, 1], branch[:, 0], id2, id1))
    # row gathers by np.take: several times faster than fancy indexing of (M, 6) rows
    f = np.take(forces, order, axis=0)
    sign = np.take(flip, order).astype(float)  # 1 - 2 flip: -1.0 or 1.0 exactly
    sign *= -2.0
    sign += 1.0
    # normal + tangential = total force on id1 from id2; the branch x_id1 - x_id2. Column
    # by column: (M, 2) slices of (M, 6) rows take numpy's slow strided path (5x slower)
    m = len(f)
    force, branch = np.empty((m, 2)), np.empty((m, 2))
    for c in (0, 1):
        np.add(f[:, c], f[:, c + 2], out=force[:, c])
        force[:, c] *= sign
        np.multiply(f[:, c + 4], sign, out=branch[:, c])
    return Contacts(np.take(id1, order), np.take(id2, order), force, branch)


__all__ = ["Frame", "build_frame", "complete_frame", "concat_parts", "blowup_reason", "canonical_contacts",
           "id_order"]
