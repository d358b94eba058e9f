"""Policies: choose one grasp proposal from an observation (they never step physics)."""

from policies.base import GraspPolicy
from policies.heuristic import POLICIES, OraclePolicy, RandomPolicy, TopScorePolicy, make_policy

__all__ = ["POLICIES", "GraspPolicy", "OraclePolicy", "RandomPolicy", "TopScorePolicy", "make_policy"]
