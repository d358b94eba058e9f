"""The A²-style learned alignment policy: model, behaviour-cloning data and training, checkpoint, policy.

``make_policy("a2")`` (:mod:`policies.registry`) builds :class:`~policies.alignment.policy.AlignmentPolicy`
from the shipped ``policies/checkpoints/alignment_v1.pt``.
"""
