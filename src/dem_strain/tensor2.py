"""The 2x2 tensor type of the package, with the derived parts continuum mechanics uses,
and the sum of outer products both halves of the paper are made of."""

from __future__ import annotations

import numpy as np

from . import kernel


class Tensor2:
    """A 2D second-order tensor, ``t[i][j]``; read-only.

    ``.symmetric`` / ``.antisymmetric`` parts, ``.volumetric`` (mean of the diagonal) and
    ``.deviatoric`` (traceless part), ``.trace``. ``np.asarray(t)`` gives the 2x2 array.
    """

    __slots__ = ("_a",)

    def __init__(self, array):
        a = np.array(array, dtype=float).reshape(2, 2)
        a.setflags(write=False)
        self._a = a

    def __array__(self, dtype=None, copy=None):
        return self._a if dtype is None else self._a.astype(dtype)

    def __getitem__(self, key):
        return self._a[key]

    def __repr__(self) -> str:
        return f"Tensor2({self._a.tolist()})"

    def __eq__(self, other) -> bool:
        return np.array_equal(self._a, np.asarray(other))

    __hash__ = None

    def __add__(self, other):
        return Tensor2(self._a + np.asarray(other))

    def __sub__(self, other):
        return Tensor2(self._a - np.asarray(other))

    @property
    def array(self) -> np.ndarray:
        return self._a

    @property
    def symmetric(self) -> "Tensor2":
        """(t + t^T) / 2: the strain of a displacement gradient, eq. (21)."""
        return Tensor2(0.5 * (self._a + self._a.T))

    @property
    def antisymmetric(self) -> "Tensor2":
        """(t - t^T) / 2: the rotation of a displacement gradient."""
        return Tensor2(0.5 * (self._a - self._a.T))

    @property
    def trace(self) -> float:
        return float(self._a[0, 0] + self._a[1, 1])

    @property
    def volumetric(self) -> float:
        """Mean of the diagonal, tr(t) / 2 (2D)."""
        return 0.5 * self.trace

    @property
    def deviatoric(self) -> "Tensor2":
        """t - (tr t / 2) I."""
        return Tensor2(self._a - self.volumetric * np.eye(2))

    @property
    def rotation_angle(self) -> float:
        """Small rotation angle of a displacement gradient: (t_yx - t_xy) / 2, counter-clockwise."""
        return float(0.5 * (self._a[1, 0] - self._a[0, 1]))

    def tolist(self) -> list:
        return self._a.tolist()

    def max_abs(self) -> float:
        return float(np.abs(self._a).max())


def outer_sum(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """sum_c a_i^c b_j^c over the rows of two (M, 2) arrays: the sums of eqs. (8) and (19)."""
    if len(a) >= _KERNEL_ROWS and a.dtype == b.dtype == np.float64 and a.shape == b.shape \
            and a.flags.c_contiguous and b.flags.c_contiguous:
        compiled = kernel.get()
        if compiled is not None:  # one pass; BLAS reads strided columns
            out = np.empty((2, 2))
            compiled.edge_sums(a, b, out)
            return out
    return a.T @ b if len(a) else np.zeros((2, 2))  # BLAS: 10x einsum at 10^6 rows


_KERNEL_ROWS = 4096  # below, the call costs more than it saves


__all__ = ["Tensor2", "outer_sum"]
