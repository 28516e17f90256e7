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

from .api import compute_moduli
from .assemblies import jammed_packing, make_assembly, write_data, write_snapshot_data
from .linear import BondNetwork, ModuliResult, solve_linear

__all__ = ["compute_moduli", "jammed_packing", "make_assembly", "write_data",
           "write_snapshot_data", "BondNetwork", "ModuliResult", "solve_linear"]
