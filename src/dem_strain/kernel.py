"""The optional compiled kernel (``dem_strain._kernel``, C, built by ``pip install``) and the
switch between it and the numpy code paths.

Each caller keeps its numpy path as the reference and asks :func:`get` for the kernel: None
when the extension was not built (no compiler on the machine), when the environment sets
``DEM_STRAIN_KERNEL=0``, or inside ``with disabled():`` (the tests run both paths and
compare them). The kernels and what they replace:

* ``parse_rows``: the numeric body of a dump frame in LAMMPS's one-space layout, correctly
  rounded (Clinger's fast path, the Eisel-Lemire algorithm of Lemire, Softw. Pract. Exper.
  51 (2021) 1700, strtod for the rest), without importing pandas; ``line_end`` and
  ``find``: the readers' row counting and frame-header search (memchr, no GIL) instead of
  ``bytes.count`` and a numpy mask;
* ``next_half_edges``, ``walk_faces``: the rotation system and the face walk of
  :mod:`dem_strain.network.fast` (one counting sort and one walk instead of an argsort and
  pointer jumping), the walk also giving the centroids and polygon vectors (20);
* ``prune_contacts``, ``network_edges``: the pruning of :mod:`dem_strain.network.graph`
  in one call (rattlers and dangling chains by a queue of leaves, floating clusters by
  union-find in the same pass, instead of Euler's formula and a second walk) and the
  network's edges;
* ``id_table``, ``rows_of_ids``, ``contact_geometry``, ``has_duplicate_contacts``: the
  id lookups, contact image shifts and branch vectors, and the duplicate-contact check of
  :meth:`Snapshot.validated`;
* ``contact_sums``, ``edge_sums``, ``periodic_displacements``, ``edge_differences``: the
  sums of the stress (8), (4), the fabric and anisotropy, the identity (25) and the
  increment (19), and the increment's displacements, one pass each.

``DEM_STRAIN_HEAP_ONLY=0`` leaves glibc's mapping of large blocks on (see below).

Where a kernel does what numpy does element by element it does the same operations in the
same order (the same numbers to the bit); the sums are summed in another order than numpy's
BLAS products (round-off).
"""

from __future__ import annotations

import os
from contextlib import contextmanager

import numpy as np

try:
    from . import _kernel as _compiled
except ImportError:  # not built: the numpy paths
    _compiled = None

_enabled = os.environ.get("DEM_STRAIN_KERNEL", "1") not in ("0", "no", "off", "false")

# Heap advised as transparent huge pages when the kernel loads (reserve_hugepage_heap):
# address space, not memory; what a frame allocates from it is faulted in 2 MB at a time.
HUGEPAGE_HEAP = 256 << 20

if _compiled is not None and _enabled:
    # glibc returns freed blocks above 128 kB to the system at once (and trims the heap
    # top), so each frame's arrays were faulted in afresh: system time that grew with the
    # machine's load (the slow runs of the same command). Keep up to 1 GB of freed memory,
    # and take every block from the heap (mmap_max 0): a 10^6-disk frame's (M, 2) arrays
    # are 34 MB, above glibc's largest mmap threshold (32 MB), and were mapped and unmapped
    # (faulted in and zeroed by the system) each time.
    if os.environ.get("DEM_STRAIN_HEAP_ONLY", "1") != "0":
        _compiled.keep_freed_memory(32 << 20, 1 << 30, 0)
        # and fault the first HUGEPAGE_HEAP of it in 2 MB pages
        _compiled.reserve_hugepage_heap(HUGEPAGE_HEAP)
    else:
        _compiled.keep_freed_memory(32 << 20, 1 << 30)


def get():
    """The compiled kernel module, or None (use the numpy path)."""
    return _compiled if _enabled else None


def equal_integers(a, b) -> bool:
    """``np.array_equal`` of two integer arrays: one memcmp by the kernel when they have the
    same shape, dtype and layout (the per-frame checks that a frame's ids or contacts are
    the frame before's: np.array_equal makes a bool array first, ~20 us at 3x10^4)."""
    if a is b:
        return True
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape:
        return False
    if (_compiled is not None and _enabled and a.dtype == b.dtype and a.dtype.kind in "iu"
            and a.flags.c_contiguous and b.flags.c_contiguous):
        return _compiled.same_bytes(a, b)
    return bool(np.array_equal(a, b))


def available() -> bool:
    """Whether the compiled kernel was built and imports."""
    return _compiled is not None


@contextmanager
def disabled():
    """Run the numpy paths inside the block (tests compare them with the kernel)."""
    global _enabled
    old, _enabled = _enabled, False
    try:
        yield
    finally:
        _enabled = old


__all__ = ["get", "available", "disabled"]
