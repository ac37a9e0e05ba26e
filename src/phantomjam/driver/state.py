"""The virtual driver as a sub-system: its parameters and its state — the traffic-rate policies
(phantomjam.driver.human, the smooth follower_stopper) and the pedal-rate foot
(phantomjam.driver.foot) and compliance (phantomjam.driver.compliance)."""

from __future__ import annotations

from typing import NamedTuple

from phantomjam.arrays import Array
from phantomjam.driver.compliance import ComplianceParams, ComplianceState
from phantomjam.driver.foot import FootParams, FootState
from phantomjam.traffic.models import CarFollowing

# the pedal-rate layers' parameters and states live with their steps (driver.foot,
# driver.compliance)
__all__ = [
    "ComplianceParams",
    "ComplianceState",
    "DriverState",
    "FollowerStopperParams",
    "FootParams",
    "FootState",
    "HumanParams",
]


class HumanParams(NamedTuple):
    """The human-like ego driver: delayed car-following intent (scalars)."""

    reaction_steps: Array
    car_following: CarFollowing
    supervision_steps: Array  # out-of-the-loop reaction time in steps
    takeover_ttc_s: Array  # hazard threshold on time-to-collision (0: never)
    anticipation_s: Array  # the HDM's extrapolation time: T_r, or 0 without it
    gap_error_cv: Array  # HDM V_s
    closing_error_per_s: Array  # HDM r_c
    error_decay: Array  # exp(−dt/τ̃) of the unit Wiener-like (OU) error processes
    pedal_move_s: Array
    brake_onset: Array
    release_coasts: Array  # 1.0: the learnt guidance moves the accelerator only, down to 0


class FollowerStopperParams(NamedTuple):
    dx0_m: Array  # (3,)
    decel_mps2: Array  # (3,)
    tracking_time_s: Array


class DriverState(NamedTuple):
    """The virtual driver's memory, errors, foot between the pedals (traffic rate), and its foot
    on them and compliance (pedal rate)."""

    memory: Array  # (delay_slots, 4) perceived (gap, v, v_lead, a_lead)
    error: Array  # (2,) unit OU processes of the gap and closing-speed errors
    foot: Array  # int32: the pedal the foot is on or moving to (0 accelerator, 1 brake)
    foot_transit_s: Array  # time left of the foot's move between the pedals (0: on it)
    pressing: FootState  # the foot's lagged command on each pedal (driver.foot)
    compliance: ComplianceState  # the adaptation δ of the intended accelerator angle
