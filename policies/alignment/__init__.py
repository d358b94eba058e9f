"""The A²-style learned alignment policy: model, behaviour-cloning data and training, checkpoint, policy.

``make_policy("a2")`` (:mod:`policies.registry`) builds :class:`~policies.alignment.policy.AlignmentPolicy`
from the shipped ``policies/checkpoints/alignment_v1.pt``; its place decisions mix it with
``alignment_place_v2.pt`` (the same network trained also on pick-n-place place phases with real grasps):
the mean of the two networks' log-probabilities.
"""
