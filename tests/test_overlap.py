"""The overlapped in-situ frame: LAMMPS computes pair/local in a second thread while the
frame's geometry is analysed (``LammpsRun(overlap=True)``, ``Trajectory.begin``); the
results are those of one thread to the bit, whatever goes wrong on the way."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.lammps

from conftest import skip_module_without_lammps  # noqa: E402

skip_module_without_lammps()

from dem_strain.errors import LammpsError  # noqa: E402
from dem_strain.protocols import LammpsRun, deck_path  # noqa: E402
from dem_strain.protocols.insitu import InSituTrajectory  # noqa: E402


class Counted(InSituTrajectory):
    """Counts the frames begun in the runner's overlapped path."""

    begun = 0

    def begin_frame(self, frame):
        self.begun += 1
        assert frame.snapshot.contacts.branch is None  # made before pair/local ran
        return super().begin_frame(frame)


def _analysed(deck: str, restart, overlap: bool, analysis=None, steps: int = 60,
              **variables):
    analysis = analysis if analysis is not None else Counted()
    with LammpsRun(deck_path(deck), {"restart": restart, "steps": 0, **variables},
                   overlap=overlap) as run:
        run.run(steps, analyze_every=10, callback=analysis)
    return analysis


@pytest.mark.parametrize("deck, variables", [("shear", {"gammadot": 0.05}),
                                             ("biaxial-walls", {})])
def test_overlapped_frames_give_the_one_thread_results_to_the_bit(prepared, deck, variables):
    one = _analysed(deck, prepared, False, **variables)
    two = _analysed(deck, prepared, True, **variables)
    assert one.begun == 0 and two.begun == len(two.result.frames) == 7
    assert two.result.as_dict() == one.result.as_dict()
    assert len(one.result.increments) == 6


def test_a_failed_beginning_is_begun_again_with_the_complete_frame(prepared):
    class Failing(Counted):
        def begin_frame(self, frame):
            super().begin_frame(frame)
            raise RuntimeError("lost on the way")

    one = _analysed("shear", prepared, False)
    two = _analysed("shear", prepared, True, Failing())
    assert two.begun == 7 and two.result.as_dict() == one.result.as_dict()


def test_a_failed_measure_is_measured_again_with_the_complete_frame(prepared):
    class Failing(Counted):
        measured = 0

        def measure_frame(self, frame):
            self.measured += 1
            raise RuntimeError("lost on the way")

    one = _analysed("shear", prepared, False)
    two = _analysed("shear", prepared, True, Failing())
    assert two.measured == 7 and two.result.as_dict() == one.result.as_dict()


def test_a_blowup_stops_an_overlapped_run(prepared):
    with LammpsRun(deck_path("shear"), {"restart": prepared, "steps": 0},
                   max_overlap=1e-9, overlap=True) as run:
        analysis = Counted()
        with pytest.raises(LammpsError, match="run blew up: overlap"):
            run.run(50, analyze_every=10, callback=analysis)
        assert analysis.result.frames == []  # no frame analysed, none half-analysed


def test_a_subclass_that_redefines_call_sees_every_frame(prepared):
    class Own(InSituTrajectory):
        calls = 0

        def __call__(self, frame):
            self.calls += 1
            super().__call__(frame)

    own = _analysed("shear", prepared, True, Own())
    assert not own.staged and own.calls == len(own.result.frames) == 7
    assert np.isfinite(np.asarray(own.result.frames[-1].stress)).all()

