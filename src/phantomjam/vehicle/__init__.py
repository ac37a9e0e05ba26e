"""The ego car: longitudinal dynamics from two pedal positions."""

from phantomjam.vehicle.dynamics import (
    VehicleParams,
    acceleration,
    drive_force_target,
    pedals_for_accel,
    powertrain_step,
    resistance,
)

__all__ = [
    "VehicleParams",
    "acceleration",
    "drive_force_target",
    "pedals_for_accel",
    "powertrain_step",
    "resistance",
]
