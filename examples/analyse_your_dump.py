"""(a) Analyse your own LAMMPS dumps in ten lines.

    python examples/analyse_your_dump.py atoms.dump contacts.dump [COLUMN MAP] [CSV DIR]

atoms.dump: ``dump custom ... id type x y radius ix iy``; contacts.dump: ``dump local`` of
``compute property/local patom1 patom2`` + ``compute pair/local fx fy p1 p2 p10 p11``, both
with ``cutoff radius``. The column map says which of your columns are ours (README).
"""

import sys

from dem_strain import analyze

atoms, contacts = sys.argv[1], sys.argv[2]
columns = sys.argv[3] if len(sys.argv) > 3 else None   # e.g. "id1=c_pp[1],...,dy=c_pl[6]"
result = analyze(atoms, contacts, columns=columns, keep_contacts=True)
print(result.frames_table()[["timestep", "coordination", "s_xx", "s_yy", "s_xy"]])
print(result.increments_table()[["from", "to", "t_xx", "t_yy", "t_xy"]])
print("total deformation gradient F = prod(I + theta_k):\n", result.deformation_gradient)
if len(sys.argv) > 4:                                   # per-contact l, h, f, dl, non-affine
    result.contacts_table().to_csv(f"{sys.argv[4]}/contacts.csv", index=False)
