"""Controllers that compute what the ego should do."""

from phantomjam.control.follower_stopper import VARIANTS, follower_stopper

__all__ = ["VARIANTS", "follower_stopper"]
