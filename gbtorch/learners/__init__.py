"""Learners: inverse models g (B, ..., n) -> (B, ..., m) with B independent parameter sets (see base.py)."""
from .base import Learner, weighted_action_error, weighted_sgd_step
from .ensemble import Ensemble

__all__ = ["Ensemble", "Learner", "weighted_action_error", "weighted_sgd_step"]
