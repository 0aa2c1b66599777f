"""Learners: inverse models g (B, ..., n) -> (B, ..., m) with B independent parameter sets."""
from .base import Learner, learner_step, weighted_action_error, weighted_sgd_step

__all__ = ["Learner", "learner_step", "weighted_action_error", "weighted_sgd_step"]
