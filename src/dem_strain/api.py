"""The notebook-sized API: analyse LAMMPS dumps in one call.

>>> from dem_strain import analyze
>>> result = analyze("atoms.dump", "contacts.dump")
>>> result.frames[0].stress, result.increments[0].displacement_gradient
>>> result.deformation_gradient
>>> analyze("atoms.dump", "contacts.dump", backend="multiprocessing", n_workers=4)
"""

from __future__ import annotations

from .readers import read_snapshots
from .readers.sources import Sources
from .trajectory import Trajectory, TrajectoryResult


def analyze(atoms: Sources, contacts: Sources, columns: str | None = None,
            method: str = "fast", walls=None, on_frame=None, *, on_increment=None,
            keep_contacts: bool = False, progress: bool | None = None,
            wall_kinematics: str = "box", non_touching: str = "drop",
            backend: str = "serial", n_workers: int | None = None, client=None,
            chunk_size: int | None = None, increment_hook=None,
            on_payload=None, timesteps: str = "paired") -> TrajectoryResult | None:
    """Read a ``dump custom`` + ``dump local`` pair and analyse every frame (streamed).

    ``atoms``, ``contacts``: a file, a glob pattern, a folder or a list of files (one file
    per frame is fine), put in time order by the timesteps inside. ``non_touching``: rows of
    pairs that do not touch (a dump without ``cutoff radius``) are dropped with a warning
    (``"drop"``), kept, or refused (``"error"``); see :func:`dem_strain.readers.read_snapshots`.
    ``timesteps``: ``"paired"`` (every timestep in both dumps, else an error) or
    ``"common"`` (only the timesteps both hold: dumps written at different intervals, or a
    run stopped between writing the two; the others skipped with one warning).

    ``columns`` maps our contact column names to theirs, e.g.
    ``"id1=c_pr[1],id2=c_pr[2],fx=fnx+ftx,fy=fny+fty,dx=dx,dy=dy"``.
    ``walls`` as in :func:`~dem_strain.readers.read_snapshots`, e.g.
    ``"xlo=wxlo,xhi=wxhi,ylo=wylo,yhi=wyhi"`` or ``{"xlo": "wxlo", ...}``: the wall fixes
    whose contacts arrays ``f_ID[1..8]`` the atoms dump holds. ``wall_kinematics``: how
    the boundary vertices move, ``"box"`` (the paper's box test) or ``"particle"``
    (:mod:`dem_strain.boundary`).
    ``keep_contacts=True`` keeps per-contact results (``result.contacts_table()``);
    ``progress`` shows a bar on stderr (None: only on a terminal). See :class:`Trajectory`.

    ``backend`` runs the increments in parallel, in the call shape of MDAnalysis:
    ``"multiprocessing"`` (``n_workers`` processes here, default one per core), ``"dask"``
    (a ``dask.distributed`` ``client`` or scheduler address, or a LocalCluster of
    ``n_workers`` made for the call), ``"mpi"`` (under ``mpiexec -n N``; the result on rank
    0, None on the others). Every backend gives the serial result bit for bit (see
    :mod:`dem_strain.parallel`); ``chunk_size`` is the increments per chunk of work.
    ``on_increment`` needs the serial backend (the increments live in the workers); on any
    backend, ``increment_hook(increment, increment_result) -> payload`` runs where the
    increment is (picklable, e.g. a module-level function) and ``on_payload(payload)`` gets
    each payload here, in frame order, just before its frame's ``on_frame``.
    """
    from .errors import InputError
    from .parallel import BACKENDS, ParallelTrajectory
    from .readers.pairing import TIMESTEPS
    if timesteps not in TIMESTEPS:
        raise InputError(f"timesteps must be one of {', '.join(TIMESTEPS)}, got {timesteps!r}")
    if backend not in BACKENDS:
        raise InputError(f"unknown backend {backend!r}; use one of {', '.join(BACKENDS)}")
    if backend == "serial":
        if increment_hook is not None:
            hook, user = increment_hook, on_increment

            def on_increment(increment, inc):
                if user is not None:
                    user(increment, inc)
                payload = hook(increment, inc)
                if on_payload is not None:
                    on_payload(payload)
        snaps = read_snapshots(atoms, contacts, columns=columns, walls=walls,
                               non_touching=non_touching, timesteps=timesteps)
        return Trajectory(method=method, on_frame=on_frame, on_increment=on_increment,
                          keep_contacts=keep_contacts, progress=progress,
                          wall_kinematics=wall_kinematics).compute(snaps).result
    if on_increment is not None:
        raise InputError("on_increment runs in this process only: use backend='serial', or "
                         "increment_hook (run where the increment is) with on_payload")
    t = ParallelTrajectory(method, on_frame, keep_contacts=keep_contacts, progress=progress,
                           backend=backend, n_workers=n_workers, client=client,
                           chunk_size=chunk_size, increment_hook=increment_hook,
                           on_payload=on_payload, wall_kinematics=wall_kinematics,
                           non_touching=non_touching, timesteps=timesteps
                           ).compute(atoms, contacts, columns, walls)
    return t.result if t.root else None


__all__ = ["analyze"]
