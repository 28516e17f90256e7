"""Elastic moduli of bonded, non-rotating disk assemblies (Kruyt & Rothenburg 1996, eqs. 31-55).

>>> from dem_strain.moduli import make_assembly, solve_linear, compute_moduli
>>> a = make_assembly(400, gamma=5.0, seed=0)
>>> r = solve_linear(a.snapshot(), kn=1.0, kt=0.5)        # exact linear response
>>> r.K, r.G, r.status, r.floppy_modes

Modules: :mod:`.theory` (eqs. (39)-(55)), :mod:`.assemblies` (jammed bonded packings,
LAMMPS data files), :mod:`.linear` (sparse solve), :mod:`.lammps_solver` (bond_style
bpm/rotational with the deck ``lammps_inputs/moduli.in``), :mod:`.api` (one JSON-ready
call), :mod:`.study` (the sweep and figures), :mod:`.cli`.
"""

# Names load lazily (scipy.spatial and scipy.sparse.linalg cost ~0.3 s to import), so the
# CLI can register ``moduli`` without paying for them on every command.
_NAMES = {"compute_moduli": "api", "jammed_packing": "assemblies",
          "make_assembly": "assemblies", "write_data": "assemblies",
          "write_snapshot_data": "assemblies", "BondNetwork": "linear",
          "ModuliResult": "linear", "solve_linear": "linear"}

__all__ = list(_NAMES)


def __getattr__(name):
    if name in _NAMES:
        from importlib import import_module
        return getattr(import_module(f".{_NAMES[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
