"""Protocols: the shipped LAMMPS decks and the runner that drives them in-situ.

This layer (and only this layer) talks to LAMMPS; importing it does not import ``lammps``
until a :class:`LammpsRun` is made. The names below are loaded on first use (PEP 562), so
that a command that only reads dumps (``dem-strain analyze``) does not pay for the runner's
imports (multiprocessing, shared memory: ~0.1 s) when the CLI registers its subcommands.
"""

from importlib import import_module

_WHERE = {"DECKS": "decks", "deck_dir": "decks", "deck_path": "decks", "Frame": "frames",
          "InSituTrajectory": "insitu", "PAIR_FIELDS": "runner", "LammpsRun": "runner",
          "AnalysisWorker": "worker"}


def __getattr__(name: str):
    if name in _WHERE:
        value = getattr(import_module(f".{_WHERE[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["DECKS", "PAIR_FIELDS", "AnalysisWorker", "Frame", "InSituTrajectory", "LammpsRun",
           "deck_dir", "deck_path"]
