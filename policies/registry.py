"""Policies by name, for the CLI, the rollout workers, the matrix and the benches.

| name | grasp phases | place phases |
|---|---|---|
| ``random`` | uniform over the proposals (seeded) | uniform over the place candidates |
| ``top_score`` | highest proposer score, skipping grasps that failed | highest candidate score |
| ``oracle`` (privileged) | best-scored grasp on an acceptable target (none: on the object nearest a target, to clear the way; after two failed grasps of one target, the other targets first) | best candidate of the relation's kind on a reference |
| ``a2`` | the A²-style alignment network, behaviour-cloned (``policies/checkpoints/alignment_v1.pt``) | the mean log-probability of that network and of the same network trained also on pick-n-place place phases with real grasps (``alignment_place_v2.pt``) |
| ``ppo`` | the same network trained by PPO on the ``Discrete(K)`` wrapper (a run's ``policy.pt``, passed as ``checkpoint``: none ships, since no PPO run here beats the behaviour-cloned ``a2``) | the same network |

Any other policy plugs in by import path (``"my_pkg.module:factory"``) or by an entry point of the
group ``graspenvs.policies`` (:mod:`graspenvs.plugins`): the factory is called as
``factory(seed=seed)`` (plus ``checkpoint=`` when one is given) and must return a
:class:`~policies.base.GraspPolicy`; unless it is a :class:`~policies.place.PhasePolicy` it acts in
both phases.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from graspenvs.plugins import POLICY_GROUP, names_with_plugins, resolve
from policies.base import GraspPolicy
from policies.heuristic import OraclePolicy, RandomPolicy, TopScorePolicy
from policies.place import OraclePlacePolicy, PhasePolicy

GRASP_POLICIES = {"random": RandomPolicy, "top_score": TopScorePolicy, "oracle": OraclePolicy}
PLACE_POLICIES = {"random": RandomPolicy, "top_score": TopScorePolicy, "oracle": OraclePlacePolicy}
# Learned policies: one alignment network for both phases. ``a2``: trained by behaviour cloning
# (policies.alignment.train); ``ppo``: the same network trained / fine-tuned by PPO (eval.train_rl).
LEARNED_POLICIES = ("a2", "ppo")
POLICY_NAMES = tuple(sorted(GRASP_POLICIES)) + LEARNED_POLICIES


def policy_names() -> tuple[str, ...]:
    """The built-in names and the installed ``graspenvs.policies`` entry points."""
    return names_with_plugins(POLICY_NAMES, POLICY_GROUP)


def resolve_policy(name: str) -> Callable[..., Any] | None:
    """None for a built-in name, else the plug-in's factory; ValueError if ``name`` is neither."""
    return resolve(name, POLICY_NAMES, POLICY_GROUP, "policy")


def make_policy(name: str, seed: int | None = None, checkpoint: str | None = None) -> PhasePolicy:
    """Build a policy by name (see the module table) for every task: a :class:`policies.place.PhasePolicy`
    whose grasp half acts in grasp phases and place half in place phases.

    ``checkpoint`` (learned policies only): ``a2``: an alignment-network checkpoint for both phases
    instead of the shipped pair (``alignment_v1.pt``, mixed with ``alignment_place_v2.pt`` for place
    decisions); ``ppo`` (required): a PPO run's ``policy.pt`` (``eval.train_rl``).
    """
    factory = resolve_policy(name)
    if factory is not None:
        policy = factory(seed=seed, **({} if checkpoint is None else {"checkpoint": checkpoint}))
        if not isinstance(policy, GraspPolicy):
            raise TypeError(f"policy {name!r} built a {type(policy).__name__}, which lacks GraspPolicy's name, "
                            "privileged, reset(seed) or act(obs, proposals, info)")
        return policy if isinstance(policy, PhasePolicy) else PhasePolicy(policy, policy)
    if name == "ppo" and checkpoint is None:
        raise ValueError("policy 'ppo' needs a checkpoint: train one with `python -m eval.train_rl` and pass "
                         "its RUN/policy.pt (graspenvs-eval --policy ppo --checkpoint RUN/policy.pt)")
    if name in LEARNED_POLICIES:
        from policies.alignment.checkpoint import PLACE_CHECKPOINT
        from policies.alignment.policy import AlignmentPolicy

        learned = AlignmentPolicy(checkpoint, seed=seed, name=name,
                                  place_checkpoint=PLACE_CHECKPOINT if checkpoint is None else None)
        return PhasePolicy(learned, learned)
    if checkpoint is not None:
        raise ValueError(f"policy {name!r} takes no checkpoint (only {list(LEARNED_POLICIES)} do)")

    def build(table):
        return table[name](seed) if name == "random" else table[name]()

    return PhasePolicy(build(GRASP_POLICIES), build(PLACE_POLICIES))
