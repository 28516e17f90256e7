"""(c) Use dem-strain's reference checks in your own project's tests.

    pytest examples/test_reference_checks.py        (or: python examples/test_reference_checks.py)

The fixtures ``dem_strain_dumps``, ``dem_strain_network``, ``dem_strain_rtol`` and
``dem_strain_prepared`` come from the pytest plugin installed with dem-strain (entry point
``pytest11``): no conftest needed. Replace the dumps by your own pipeline's output.
"""

import numpy as np
import pytest

from dem_strain import ContactNetwork, Increment, analyze
from dem_strain.local import local_strain
from dem_strain.testing import (assert_identity, assert_local_average,
                                assert_strain_matches_cell, assert_stress_matches_virial,
                                assert_tensor_close, deformed)


def test_my_dumps_strain_matches_the_cell(dem_strain_dumps, dem_strain_rtol):
    # your pipeline would write these dumps; here the plugin wrote a known deformation
    result = analyze(dem_strain_dumps.atoms, dem_strain_dumps.contacts)
    assert_strain_matches_cell(result, rtol=dem_strain_rtol)
    for inc in result.increments:
        assert_tensor_close(inc.displacement_gradient, dem_strain_dumps.gradient,
                            rtol=dem_strain_rtol, atol=1e-14)


def test_tessellation_identity_and_local_fields(dem_strain_network):
    snap = dem_strain_network(200, seed=3)
    net = ContactNetwork().compute(snap)
    assert_identity(net)                                  # (25)
    moved = deformed(snap, [[0.02, 0.05], [0.0, -0.01]], fluctuation=0.05)
    inc = Increment(net).compute(moved)
    assert_strain_matches_cell(inc)                       # (19) = (15) = cell
    assert_local_average(local_strain(inc))               # polygons average to (19)


def test_a_wrong_answer_is_caught(dem_strain_network):
    net = ContactNetwork().compute(dem_strain_network(50))
    with pytest.raises(AssertionError, match="differs by"):
        assert_tensor_close(np.eye(2) * 1.001, np.eye(2), rtol=1e-10, what="demo")
    assert_identity(net)


@pytest.mark.lammps
def test_lammps_virial_equals_contact_stress(dem_strain_prepared):
    from dem_strain.protocols import LammpsRun, deck_path
    with LammpsRun(deck_path("shear"), {"restart": dem_strain_prepared, "steps": 0,
                                        "gammadot": 0.05}) as run:
        for frame in run.run(200, analyze_every=100):
            assert_stress_matches_virial(frame)


if __name__ == "__main__":
    raise SystemExit(pytest.main([__file__, "-q"]))
