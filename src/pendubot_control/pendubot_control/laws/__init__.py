"""The registry of the controller's laws: mode and method names -> their LawSpec.

``MODE_LAWS``: the law of each mode with one (``idle`` is zero; ``swingup`` is the
``SWINGUP`` law named by the parameter ``swingup_method``). ``PARTS``: what the laws and
the switching share (setpoint, gain design, catch region), built first. Each law module
holds the law, its builder and its parameters (``LawSpec.params``, each with its group);
adding a law is one module plus one line here (docs/architecture.md).
"""
from __future__ import annotations

from typing import Dict, Tuple

from . import (balance, catch, energy, excitation, lyapunov, noncollocated, output_feedback,
               pfl, suboptimal, trajectory)
from .base import BuildContext, Law, LawSpec, Params, StepContext, build_parts

PARTS: Tuple[LawSpec, ...] = (balance.SETPOINT, balance.DESIGN, catch.PART,
                              output_feedback.PART)

MODE_LAWS: Dict[str, LawSpec] = {
    "balance": balance.LAW,
    "suboptimal": suboptimal.LAW,
    "excitation": excitation.LAW,
}

SWINGUP: Dict[str, LawSpec] = {
    "pfl": pfl.LAW,
    "energy": energy.LAW,
    "lyapunov": lyapunov.LAW,
    "trajectory": trajectory.LAW,
    "noncollocated": noncollocated.LAW,
}

__all__ = ["BuildContext", "Law", "LawSpec", "Params", "StepContext", "build_parts",
           "PARTS", "MODE_LAWS", "SWINGUP", "register", "unregister", "specs",
           "swingup_params", "mode_params"]


def specs() -> Tuple[LawSpec, ...]:
    """Everything the controller builds, in build order."""
    return PARTS + tuple(MODE_LAWS.values()) + tuple(SWINGUP.values())


def swingup_params() -> tuple:
    """The parameters of the swing-up methods' law modules, in registry order."""
    return tuple(s for law in SWINGUP.values() for s in law.params)


def mode_params() -> tuple:
    """The parameters of the modes' law modules, in registry order."""
    return tuple(s for law in MODE_LAWS.values() for s in law.params)


def register(name: str, law: LawSpec) -> None:
    """Add ``law`` as the swing-up method ``name`` at run time (what a line in SWINGUP
    does); the parameter table is rebuilt to hold its parameters and the method."""
    SWINGUP[name] = law
    _rebuild_table()


def unregister(name: str) -> None:
    """Undo ``register``."""
    SWINGUP.pop(name, None)
    _rebuild_table()


def _rebuild_table() -> None:
    from .. import parameters

    parameters.rebuild()
