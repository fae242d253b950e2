"""pendubot_model: plant parameters, dynamics, energy, equilibria, linearisation, RK4, the
encoders and the simulated plant's stepper.

Pure Python (numpy); no ROS imports. Convention: docs/conventions.md.
"""
from .params import Plant, config_dir, list_plants, load_plant, plant_from_dict
from .dynamics import C, D, f, f_scalar, forward_dynamics, friction, g, scalar_params
from .energy import energy_top, kinetic, potential, total, total_scalar
from .equilibria import equilibrium, is_equilibrium, named_equilibrium, wrap
from .linearize import (controllability_margin, controllability_matrix, elbow_damping_limit,
                        is_controllable, linearize)
from .integrate import Integrator, rk4_step, saturate, simulate
from .torque_gate import TorqueGate
from .encoder import encoder_count, quantise
from .plant_stepper import HeldCommand, PlantStepper, Sample

__all__ = [
    "Plant", "config_dir", "list_plants", "load_plant", "plant_from_dict",
    "C", "D", "f", "f_scalar", "forward_dynamics", "friction", "g", "scalar_params",
    "energy_top", "kinetic", "potential", "total", "total_scalar",
    "equilibrium", "is_equilibrium", "named_equilibrium", "wrap",
    "controllability_margin", "controllability_matrix", "elbow_damping_limit", "is_controllable",
    "linearize",
    "Integrator", "rk4_step", "saturate", "simulate", "TorqueGate",
    "encoder_count", "quantise", "HeldCommand", "PlantStepper", "Sample",
]
