"""Policies: choose one grasp proposal from an observation (they never step physics)."""

from policies.base import GraspPolicy
from policies.heuristic import OraclePolicy, RandomPolicy, TopScorePolicy
from policies.registry import GRASP_POLICIES, POLICY_NAMES, make_policy

__all__ = ["GRASP_POLICIES", "POLICY_NAMES", "GraspPolicy", "OraclePolicy", "RandomPolicy", "TopScorePolicy",
           "make_policy"]
