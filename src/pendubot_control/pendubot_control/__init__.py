"""pendubot_control: the Pendubot's controller library (pure; no ROS) and its nodes.

    from pendubot_control import ControllerConfig, PendubotController
    ctl = PendubotController(plant, ControllerConfig.for_plant(plant.name, {"target": "top"}))

Package map: docs/architecture.md.
"""
from .controller import PendubotController, StepResult
from .parameters import ControllerConfig

__all__ = ["PendubotController", "StepResult", "ControllerConfig"]
