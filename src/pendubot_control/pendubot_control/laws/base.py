"""The contract every control law keeps, and what it is built from (pure; no ROS).

A law is an object with

    reset()                     forget what it learnt (the controller's reset)
    __call__(t, x_hat, ctx)     -> u, the input in the plant's native unit (unsaturated)

(``Law`` gives defaults for the optional rest: ``phase``, ``energy_target``, ``carry``.)

built by ``LawSpec.build(BuildContext)``. The controller builds every registered law when
it starts and, on a live parameter change, rebuilds exactly the parts whose parameter
groups changed (``ParamSpec.group``), or whose model or ``needs`` were rebuilt
(``build_parts``). A builder reads its parameters through ``ctx.params``, which refuses a
name outside the part's groups, so a part cannot depend on a parameter without its change
triggering the rebuild.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Dict, Mapping, Optional, Sequence, Tuple


@dataclass(frozen=True)
class LawSpec:
    """A buildable part: ``groups`` are the parameter groups it is built from, ``needs``
    the parts (by name) whose results it uses; ``build(ctx) -> part``; ``params``: the
    parameters its module adds to the controller's table (ParamSpec with their group);
    ``check(model, cfg)``: a swing-up method's ValueError(reason) where it cannot work,
    asked when a configuration selecting it is asked for, before anything is built."""

    name: str
    groups: Tuple[str, ...]
    build: Callable[["BuildContext"], Any]
    needs: Tuple[str, ...] = ()
    params: Tuple[Any, ...] = ()
    check: Optional[Callable[[Any, Any], None]] = None


class Params:
    """The values of some parameter groups, by attribute or item; any other name raises."""

    __slots__ = ("_cfg", "_names", "_owner")

    def __init__(self, cfg, names, owner: str):
        self._cfg, self._names, self._owner = cfg, frozenset(names), owner

    def __getitem__(self, name: str) -> Any:
        if name not in self._names:
            raise KeyError(f"{self._owner}: {name!r} is not in its parameter groups")
        return self._cfg[name]

    __getattr__ = __getitem__


@dataclass
class BuildContext:
    """What a builder gets: the model in use, its parameters, the parts it needs, and the
    part it replaces (``old``, None at the first build) with ``same_model`` and
    ``own_changed`` (its groups or the model changed, not only a part it needs)."""

    model: Any
    params: Params
    parts: Mapping[str, Any]
    old: Any = None
    same_model: bool = False
    own_changed: bool = True


@dataclass
class StepContext:
    """What a law may read in one step: the time the mode was entered and the number of
    entries so far (``entry`` changes when a mode is entered), the setpoint in use (slewing
    setpoints move it), its balance gain, the error to it (angles wrapped) and the energies
    (zero hanging; ``E_top`` upright)."""

    t_mode: float
    entry: int
    x_sp: Sequence[float]
    u_eq: float
    K: Sequence[float]
    e: Sequence[float]
    E: float
    E_sp: float
    E_top: float
    disturbance: float = 0.0  # the shoulder torque the model misses (Observer), native unit
    y: Sequence[float] = ()   # the newest sample (stamp, q1, q2), as measured
    output: Any = None        # balance: the output feedback at the setpoint in use (OutputDesign)


class Law:
    """Base of the laws: no state to reset, no sub-phase, the setpoint's energy as target."""

    phase = ""

    def reset(self) -> None:
        pass

    def carry(self, old: "Law") -> None:
        """Go on from ``old``, the law this one replaces when the model in use changes
        (model adaptation): the swing in progress goes on."""

    def energy_target(self, ctx: StepContext) -> float:
        """The energy the law drives to (reported as ControllerState.energy_target)."""
        return ctx.E_sp

    def __call__(self, t: float, x_hat: Sequence[float], ctx: StepContext) -> float:
        raise NotImplementedError


def build_parts(specs: Sequence[LawSpec], groups: Mapping[str, Sequence[str]], model, cfg,
                old: Optional[Tuple[Any, Any, Dict[str, Any]]] = None) -> Dict[str, Any]:
    """Build ``specs`` (in order; a part's needs come before it) on ``model`` with the
    configuration ``cfg``. ``old`` = (its model, its cfg, its parts): a part whose groups
    have the same values, on the same model, needing no rebuilt part, is taken over as it
    is. Raises ValueError(reason) when a part cannot be built."""
    parts: Dict[str, Any] = {}
    old_parts = old[2] if old is not None else {}
    for spec, names, rebuild, same_model, own_changed in _plan(specs, groups, model, cfg, old):
        prev = old_parts.get(spec.name)
        if not rebuild:
            parts[spec.name] = prev
            continue
        ctx = BuildContext(model, Params(cfg, names, spec.name),
                           {n: parts[n] for n in spec.needs}, prev, same_model, own_changed)
        parts[spec.name] = spec.build(ctx)
    return parts


def rebuilt(specs: Sequence[LawSpec], groups: Mapping[str, Sequence[str]], model, cfg,
            old: Tuple[Any, Any, Dict[str, Any]]) -> list:
    """The names of the parts ``build_parts`` would build anew (the others it takes over),
    decided without building anything."""
    return [plan[0].name for plan in _plan(specs, groups, model, cfg, old) if plan[2]]


def _plan(specs, groups, model, cfg, old):
    """Per spec: (spec, its parameter names, rebuild?, same_model, own_changed)."""
    rebuilt_names = set()
    old_model, old_cfg, old_parts = old if old is not None else (None, None, {})
    for spec in specs:
        names = [n for g in spec.groups for n in groups.get(g, ())]
        prev = old_parts.get(spec.name)
        same_model = prev is not None and old_model is model
        own_changed = not same_model or any(not same_value(old_cfg[n], cfg[n]) for n in names)
        rebuild = prev is None or own_changed or bool(rebuilt_names.intersection(spec.needs))
        if rebuild:
            rebuilt_names.add(spec.name)
        yield spec, names, rebuild, same_model, own_changed


def same_value(a, b) -> bool:
    """Equal values, nan equal to nan (an unchanged 'automatic')."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b
