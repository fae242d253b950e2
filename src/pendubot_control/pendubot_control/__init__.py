"""pendubot_control: the Pendubot's controller library (pure; no ROS) and its nodes.

    from pendubot_control import ControllerConfig, PendubotController
    ctl = PendubotController(plant, ControllerConfig.for_plant(plant.name, {"target": "top"}))

Package map: docs/architecture.md.

The names are loaded at first use: the controller's import (its designs need scipy.signal,
about 1 s) is not paid by what needs only a light module of the package (the supervisor's
``safety``, the launcher's ``modes``).
"""
__all__ = ["PendubotController", "StepResult", "ControllerConfig"]

_WHERE = {"PendubotController": "controller", "StepResult": "controller",
          "ControllerConfig": "parameters"}


def __getattr__(name):
    if name in _WHERE:
        import importlib

        return getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
