"""The observation an RL agent on proposals gets: the ``Discrete(K)`` wrapper's, grounded as the A²-style policy sees it.

:class:`GroundedProposals` wraps a :class:`graspenvs.proposal_wrapper.ProposalActionWrapper` and
changes two things, so the network the agent trains is exactly :class:`policies.alignment.model.AlignmentNet`
(and a behaviour-cloned checkpoint can initialise it):

* ``instruction`` (384,) — the clause's MiniLM embedding **projected onto the seen sentences**
  (:meth:`grasp_models.language.grounding.SeenProjection.project`) instead of the wrapper's text;
* ``colour`` (M, 2) — each observed point's match to the clause's colour name
  (:func:`grasp_models.language.grounding.colour_match`; zeros without a colour word), kept on the
  object whose shape fits a place reference's name as the policy does (:func:`policies.alignment.policy.ground_clause`).

It also offers ``action_masks()`` (the method sb3-contrib's ``MaskablePPO`` calls): the real
proposals, minus grasps that already failed in this episode while others remain
(:class:`policies.heuristic.FailedGraspMemory`, the memory ``top_score``, ``oracle`` and ``a2`` use,
so an agent is measured under the same rules as the baselines).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from grasp_models.language.grounding import COLOUR_FEATURES
from grasp_models.language.text_embedding import EMBEDDING_DIM
from graspenvs.language import instruction_for_phase
from graspenvs.proposal_wrapper import ProposalActionWrapper
from policies.alignment.policy import ground_clause
from policies.heuristic import FailedGraspMemory


class GroundedProposals(gym.Wrapper):
    """See the module docstring. ``env`` must be a :class:`ProposalActionWrapper` (not wrapped further)."""

    def __init__(self, env: ProposalActionWrapper):
        if not isinstance(env, ProposalActionWrapper):
            raise TypeError(f"GroundedProposals wraps a ProposalActionWrapper directly, got {type(env).__name__}")
        super().__init__(env)
        m = env.num_points
        self.observation_space = spaces.Dict({**env.observation_space.spaces,
                                              "instruction": spaces.Box(-1.0, 1.0, (EMBEDDING_DIM,), np.float32),
                                              "colour": spaces.Box(0.0, 1.0, (m, COLOUR_FEATURES), np.float32)})
        self.memory = FailedGraspMemory()
        self._mask = np.zeros(env.num_proposals, dtype=bool)

    def _ground(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        base: ProposalActionWrapper = self.env
        phase = base.last_info.get("phase", "grasp")
        text = instruction_for_phase(base.last_obs["instruction"], phase)
        obs = dict(obs)
        obs["instruction"], obs["colour"] = ground_clause(text, base.last_obs, obs["points"], obs["point_mask"])
        mask = obs["proposal_mask"] > 0
        if phase != "place" and mask.any():
            mask[: len(base.proposals)] &= self.memory.allowed(base.proposals)
        self._mask = mask
        return obs

    def action_masks(self) -> np.ndarray:
        """(K,) bool: the actions an agent may choose now (all False only when nothing was proposed:
        then any action ends the episode, as in the wrapped env)."""
        return self._mask.copy() if self._mask.any() else np.ones_like(self._mask)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.memory.reset()
        return self._ground(obs), info

    def step(self, action):
        base: ProposalActionWrapper = self.env
        a = int(np.asarray(action))
        if 0 <= a < len(base.proposals) and base.last_info.get("phase", "grasp") != "place":
            self.memory.chose(base.proposals, a)
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.memory.update(info)
        return self._ground(obs), reward, terminated, truncated, info
