"""Control-loaded pedals: 1-DOF rotational pedal physics (MODEL.md §4d)."""

from phantomjam.pedal.dynamics import DEFAULT, PedalParams, elastic_force, pedal_step

__all__ = ["DEFAULT", "PedalParams", "elastic_force", "pedal_step"]
