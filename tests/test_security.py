"""No CLI argument or API parameter can inject a LAMMPS command; readers never evaluate input."""

from __future__ import annotations

import pytest

from dem_strain.cli import main
from dem_strain.errors import InputError
from dem_strain.protocols.decks import deck_path
from dem_strain.protocols.runner import LammpsRun
from dem_strain.readers import read_dump_custom

pytestmark = pytest.mark.lammps

INJECTIONS = [
    "x\nshell touch /tmp/dem-strain-pwned",
    "x shell touch /tmp/dem-strain-pwned",
    "${shell}",
    "$(v_x)",
    "a & shell ls",
    "a # comment",
    "'quoted'",
]


@pytest.mark.parametrize("value", INJECTIONS)
def test_runner_refuses_values_that_could_carry_a_command(value, tmp_path):
    with pytest.raises(InputError, match="may reach LAMMPS"):
        LammpsRun(deck_path("shear"), {"restart": value, "steps": 0})


@pytest.mark.parametrize("name", ["a b", "x;y", "$x", "1abc", ""])
def test_runner_refuses_odd_variable_names(name):
    with pytest.raises(InputError, match="not a plain identifier"):
        LammpsRun(None, {name: 1})


@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_runner_refuses_non_finite_numbers(value):
    with pytest.raises(InputError, match="finite number"):
        LammpsRun(None, {"mu": value})


def test_cli_numbers_are_numbers(capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["run", "shear", "--out", str(tmp_path), "--strain", "0.01; shell ls"])
    assert exc.value.code != 0
    with pytest.raises(SystemExit):
        main(["run", "shear", "--out", str(tmp_path), "--particles", "nan"])
    assert "--particles" in capsys.readouterr().err


def test_cli_path_with_a_command_is_refused(capsys, tmp_path):
    bad = tmp_path / "a b&shell ls"
    bad.write_text("")
    rc = main(["run", "shear", "--out", str(tmp_path / "o"), "--restart", str(bad)])
    assert rc != 0
    err = capsys.readouterr().err
    assert "may reach LAMMPS" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o" / "results.json").exists()


def test_readers_do_not_evaluate_input(tmp_path):
    dump = tmp_path / "evil.dump"
    dump.write_text("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n1\n"
                    "ITEM: BOX BOUNDS pp pp pp\n0 1\n0 1\n-0.5 0.5\n"
                    "ITEM: ATOMS id x y\n1 __import__('os').system('touch /tmp/x') 0.5\n")
    with pytest.raises(InputError):
        list(read_dump_custom(dump))
