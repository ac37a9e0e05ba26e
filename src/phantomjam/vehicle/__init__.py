"""The ego car: longitudinal dynamics from two pedal positions."""

from phantomjam.vehicle.dynamics import (
    CarMotion,
    VehicleParams,
    acceleration,
    car_substep,
    drive_force_target,
    pedals_for_accel,
    powertrain_step,
    resistance,
)

__all__ = [
    "CarMotion",
    "VehicleParams",
    "acceleration",
    "car_substep",
    "drive_force_target",
    "pedals_for_accel",
    "powertrain_step",
    "resistance",
]
