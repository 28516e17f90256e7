"""Every strain definition on the same increments, against the boundary's own deformation.

>>> from dem_strain.methods import compare
>>> result = compare("atoms.dump", "contacts.dump", methods=["kruyt-rothenburg", "liao"])
>>> result.table()          # pandas: one row per method and increment
>>> result.summary()        # one row per method: error against the reference, seconds

The reference is what the boundary did: in a periodic cell the cell's F1 F0^-1 - I, which
Kruyt & Rothenburg (1996) show their (19) equals (their (29), (30)); between walls the wall
box's stretch diag(dLx / Lx, dLy / Ly); on a free boundary there is none. Errors are
relative, ||theta - reference|| / ||reference|| (Frobenius), per increment.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np

from ..errors import InputError, NetworkError
from ..snapshot import Snapshot
from ..snapshot import continue_cell
from ..trajectory import compose
from .definitions import METHODS
from .kinematics import MethodError

DEFAULT_METHODS = tuple(METHODS)


def reference_gradient(reference: Snapshot, current: Snapshot) -> tuple[str, np.ndarray | None]:
    """(kind, gradient) of the boundary's deformation over the increment: ``"cell"`` with
    H1 H0^-1 - I (box flips undone), ``"walls"`` with the wall box's stretch, or
    ``"none"`` with None (a free assembly has no boundary that deforms)."""
    if reference.cell.periodic:
        cur = continue_cell(reference, current)
        return "cell", cur.cell.matrix @ np.linalg.inv(reference.cell.matrix) - np.eye(2)
    if reference.walls is not None and current.walls is not None:
        w0, w1 = reference.walls, current.walls
        return "walls", np.diag([(w1.xhi - w1.xlo) / (w0.xhi - w0.xlo) - 1.0,
                                 (w1.yhi - w1.ylo) / (w0.yhi - w0.ylo) - 1.0])
    return "none", None


def relative_error(theta, reference) -> float | None:
    """||theta - reference||_F / ||reference||_F (None without a reference or a theta, or
    when the reference is zero)."""
    if theta is None or reference is None:
        return None
    ref = np.asarray(reference, dtype=float)
    scale = np.linalg.norm(ref)
    diff = np.linalg.norm(np.asarray(theta, dtype=float) - ref)
    if scale == 0.0:
        return None  # no deformation to be relative to (the JSON stays strict: no inf)
    return float(diff / scale)


def parse_methods(methods: str | Sequence[str] | None) -> list[str]:
    """Method names from a list or a comma-separated string; unknown names are an error."""
    if methods is None:
        return list(DEFAULT_METHODS)
    if isinstance(methods, str):
        methods = [m.strip() for m in methods.split(",") if m.strip()]
    names = list(methods)
    unknown = [m for m in names if m not in METHODS]
    if unknown or not names:
        raise InputError(f"unknown strain method(s) {', '.join(unknown) or '(none given)'}; "
                         f"known: {', '.join(METHODS)}")
    return names


@dataclass
class CompareResult:
    """Per increment, the reference and every method's gradient, cost and error.

    ``increments``: list of dicts ``{"from", "to", "reference", "methods": {name: {...}}}``
    where each method entry holds ``displacement_gradient`` (None when it refused),
    ``seconds``, ``error`` and ``refused`` (the reason, or None).
    """

    methods: list
    reference_kind: str = "none"
    increments: list = field(default_factory=list)
    n_particles: int = 0
    read_seconds: float = 0.0

    # -- per method -------------------------------------------------------------------------
    def gradients(self, name: str) -> list:
        return [inc["methods"][name]["displacement_gradient"] for inc in self.increments]

    def errors(self, name: str) -> np.ndarray:
        e = [inc["methods"][name]["error"] for inc in self.increments]
        return np.array([np.nan if x is None else x for x in e], dtype=float)

    def seconds(self, name: str) -> float:
        return float(sum(inc["methods"][name]["seconds"] for inc in self.increments))

    def refusals(self, name: str) -> list:
        return [inc["methods"][name]["refused"] for inc in self.increments
                if inc["methods"][name]["refused"] is not None]

    def total(self, name: str) -> np.ndarray | None:
        """Composed F = prod (I + theta_k) of the method (None if it refused anywhere)."""
        g = self.gradients(name)
        if not g or any(x is None for x in g):
            return None
        return compose(g)

    def reference_total(self) -> np.ndarray | None:
        refs = [inc["reference"] for inc in self.increments]
        if not refs or any(r is None for r in refs):
            return None
        return compose(refs)

    def total_error(self, name: str) -> float | None:
        """||F_method - F_ref|| / ||F_ref - I|| of the composed totals."""
        F, R = self.total(name), self.reference_total()
        if F is None or R is None:
            return None
        return relative_error(F - np.eye(2), R - np.eye(2))

    # -- output -----------------------------------------------------------------------------
    def as_dict(self) -> dict:
        out = {"reference": {"kind": self.reference_kind,
                             "increments": [{"from": i["from"], "to": i["to"],
                                             "displacement_gradient": _list(i["reference"])}
                                            for i in self.increments]},
               "n_particles": self.n_particles, "n_increments": len(self.increments),
               "read_seconds": self.read_seconds,
               "error_definition": "||theta - reference||_F / ||reference||_F per increment",
               "methods": {}}
        R = self.reference_total()
        out["reference"]["deformation_gradient"] = _list(R)
        n = max(len(self.increments), 1)
        for name in self.methods:
            err = self.errors(name)
            finite = err[np.isfinite(err)]
            incs = []
            for i in self.increments:
                m = i["methods"][name]
                incs.append({"from": i["from"], "to": i["to"], **m,
                             "displacement_gradient": _list(m["displacement_gradient"])})
            F = self.total(name)
            out["methods"][name] = {
                "increments": incs, "seconds": self.seconds(name),
                "seconds_per_increment": self.seconds(name) / n,
                "max_error": float(finite.max()) if len(finite) else None,
                "median_error": float(np.median(finite)) if len(finite) else None,
                "refused": len(self.refusals(name)),
                "deformation_gradient": _list(F), "total_error": self.total_error(name)}
        return out

    def table(self):
        """One row per (method, increment): gradient components, seconds, error, refusal."""
        import pandas as pd
        rows = []
        for i in self.increments:
            ref = i["reference"]
            for name in self.methods:
                m = i["methods"][name]
                g = m["displacement_gradient"]
                g = np.full((2, 2), np.nan) if g is None else np.asarray(g)
                r = np.full((2, 2), np.nan) if ref is None else np.asarray(ref)
                rows.append({"method": name, "from": i["from"], "to": i["to"],
                             "t_xx": g[0, 0], "t_xy": g[0, 1], "t_yx": g[1, 0], "t_yy": g[1, 1],
                             "ref_xx": r[0, 0], "ref_xy": r[0, 1], "ref_yx": r[1, 0],
                             "ref_yy": r[1, 1], "error": m["error"], "seconds": m["seconds"],
                             "used": m.get("used"), "refused": m["refused"]})
        return pd.DataFrame(rows)

    def summary(self):
        """One row per method: max and median error, total error, seconds, refusals."""
        import pandas as pd
        d = self.as_dict()["methods"]
        return pd.DataFrame([{"method": k, "max_error": v["max_error"],
                              "median_error": v["median_error"],
                              "total_error": v["total_error"], "seconds": v["seconds"],
                              "seconds_per_increment": v["seconds_per_increment"],
                              "refused": v["refused"]} for k, v in d.items()])


def _list(a):
    return None if a is None else np.asarray(a, dtype=float).tolist()


def run_method(name: str, reference: Snapshot, current: Snapshot, **options) -> dict:
    """One method on one increment, timed; a refusal is recorded with its reason."""
    fn = METHODS[name]
    t0 = time.perf_counter()
    try:
        res = fn(reference, current, **options)
        seconds = time.perf_counter() - t0
        return {**res.as_dict(), "seconds": seconds, "refused": None}
    except (MethodError, NetworkError) as err:
        return {"displacement_gradient": None, "seconds": time.perf_counter() - t0,
                "refused": err.problem}


def compare_snapshots(snapshots: Iterable[Snapshot], methods=None, *, every: int = 1,
                      cutoff: float | None = None, network: str = "fast") -> CompareResult:
    """Run each method on the increments between frames 0, every, 2 every, ... of
    ``snapshots`` (streamed: two frames in memory)."""
    names = parse_methods(methods)
    if int(every) < 1:
        raise InputError(f"every must be >= 1, got {every}")
    result = CompareResult(methods=names)
    # scipy's modules cost ~0.1-1 s to import the first time: not a cost of any definition
    import scipy.sparse.csgraph  # noqa: F401
    import scipy.spatial  # noqa: F401
    previous = None
    it = iter(snapshots)
    k = 0
    t_read = time.perf_counter()
    for snap in it:
        if k % every:
            k += 1
            continue
        k += 1
        result.read_seconds += time.perf_counter() - t_read
        if previous is None:
            result.n_particles = snap.n_particles
        else:
            kind, ref = reference_gradient(previous, snap)
            result.reference_kind = kind
            entry = {"from": int(previous.timestep), "to": int(snap.timestep),
                     "reference": ref, "methods": {}}
            for name in names:
                m = run_method(name, previous, snap, cutoff=cutoff, network=network)
                m["error"] = relative_error(m["displacement_gradient"], ref)
                entry["methods"][name] = m
            result.increments.append(entry)
        previous = snap
        t_read = time.perf_counter()
    if not result.increments:
        raise InputError("compare needs at least two frames (one increment)")
    return result


def compare(atoms: str | os.PathLike, contacts: str | os.PathLike, methods=None,
            columns: str | None = None, *, walls=None, every: int = 1,
            cutoff: float | None = None, timesteps: str = "paired") -> CompareResult:
    """Read a ``dump custom`` + ``dump local`` pair and run each strain definition on every
    increment (``every``-th frame). ``methods``: names of :data:`METHODS` (default: all);
    ``columns`` and ``timesteps`` as for :func:`dem_strain.analyze` (``"common"``: only the
    timesteps both dumps hold); ``cutoff`` for ``falk-langer``."""
    from ..readers import read_snapshots
    return compare_snapshots(read_snapshots(atoms, contacts, columns=columns, walls=walls,
                                            timesteps=timesteps),
                             methods, every=every, cutoff=cutoff)


__all__ = ["compare", "compare_snapshots", "CompareResult", "reference_gradient",
           "relative_error", "parse_methods", "run_method", "DEFAULT_METHODS"]
