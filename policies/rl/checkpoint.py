"""Where the PPO-trained policy lives: the actor's alignment network, in the alignment-policy file format.

:func:`policies.rl.train.main` writes a run's actor as ``policy.pt`` (format and loader:
:mod:`policies.alignment.checkpoint`), so ``make_policy("ppo", checkpoint=...)`` and
``graspenvs-eval --policy ppo [--checkpoint FILE]`` run it exactly like the behaviour-cloned ``a2``.
"""

from __future__ import annotations

from pathlib import Path

DEFAULT_PPO_CHECKPOINT = Path(__file__).resolve().parents[1] / "checkpoints" / "ppo_v1.pt"
