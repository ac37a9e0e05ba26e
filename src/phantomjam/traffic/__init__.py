"""Traffic cars: the IDM family of car-following models (Treiber & Kesting 2013)."""

from phantomjam.traffic.models import MODELS, CarFollowing, acc, accel, cah, free_accel, idm, iidm

__all__ = ["MODELS", "CarFollowing", "acc", "accel", "cah", "free_accel", "idm", "iidm"]
