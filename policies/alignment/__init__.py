"""The A²-style learned alignment policy: model, behaviour-cloning data and training, checkpoint, policy.

``make_policy("a2")`` (:mod:`policies.registry`) builds two :class:`~policies.alignment.policy.AlignmentPolicy`
halves: grasp decisions from the shipped ``policies/checkpoints/alignment_v1.pt``, place decisions from
``alignment_place_v1.pt`` (the same network trained also on pick-n-place place phases with real grasps).
"""
