"""The A²-style alignment policy as a :class:`policies.base.GraspPolicy` (grasp and place phases)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from grasp_models.language.grounding import grounded_text
from grasp_models.language.shape_grounding import grounded_observation
from graspenvs.grasp_set import GraspSet
from graspenvs.language import instruction_for_phase
from graspenvs.proposals import phase_region, proposal_features, sample_scene_points
from graspenvs.threads import compute_threads
from policies.alignment.checkpoint import load_checkpoint
from policies.heuristic import FailedGraspMemory

SHAPE_GROUNDING_MODES = ("unseen", "all", "off")  # AlignmentPolicy(shape_grounding=…)
# The default: every coloured place reference, seen labels too (chosen on val and on fresh seen-object
# scenes, docs/models.md "Shape grounding for seen labels too"; references that are not seen labels,
# e.g. the unseen split's, are grounded the same way in "unseen" and "all").
DEFAULT_SHAPE_GROUNDING = "all"
# Clearing the way (AlignmentPolicy(clear_way=True)): when a top-down probe grasp at some cloud point
# outscores every real proposal by more than this many logits, the network sees the named object where
# no proposal is, and the policy lifts what lies nearest to that point instead. Chosen on 60 fresh
# seen-object pick-n-place scenes (env seeds 1 700 000 – 1 700 059, first decisions): the 5 decisions
# above it all had no proposal on an acceptable target; the largest margin of a decision that had one was 4.3.
CLEAR_WAY_MARGIN = 5.0
PROBE_STRIDE = 4            # every 4th sampled point (of the checkpoint's num_points) gets a probe grasp
PROBE_WIDTH = 0.04          # m: the probes' opening
PROBE_QUAT_WXYZ = (0.0, 1.0, 0.0, 0.0)   # TCP +z (approach) pointing down, closing along world −y


def ground_clause(text: str, obs: dict[str, Any], points: np.ndarray, point_mask: np.ndarray,
                  shape_grounding: str = DEFAULT_SHAPE_GROUNDING) -> tuple[np.ndarray, np.ndarray]:
    """The network's language inputs for the clause ``text``: (instruction (384,), colour (M, 2)) of the
    sampled ``points`` (M, 6), as the policy and the RL observation (:mod:`policies.rl.observation`) feed
    them. ``shape_grounding`` (:data:`SHAPE_GROUNDING_MODES`): where the colour match of a coloured place
    reference is kept on the same-coloured object whose shape fits its name
    (:func:`~grasp_models.language.shape_grounding.disambiguate_reference`) — ``"all"`` for every one,
    ``"unseen"`` only for references that are not seen labels, ``"off"`` never (the colour match alone)."""
    if shape_grounding not in SHAPE_GROUNDING_MODES:
        raise ValueError(f"shape_grounding: expected {SHAPE_GROUNDING_MODES}, got {shape_grounding!r}")
    if shape_grounding == "off":
        return grounded_text(text, points, point_mask)
    return grounded_observation(text, obs, points, point_mask, seen_labels=shape_grounding == "all")


class AlignmentPolicy:
    """Chooses the proposal with the highest :class:`~policies.alignment.model.AlignmentNet` logit.

    Not privileged: it sees the proposals, ``num_points`` cloud points on objects (sampled with the
    policy's rng, reseeded by ``reset``), and the instruction text; never the segmentation or the
    targets. The first decision of a process builds the seen-sentence projection (~900 MiniLM
    encodings, ~2 s); later ones reuse it. In grasp phases grasps that already failed this episode
    are skipped while others remain (:class:`~policies.heuristic.FailedGraspMemory`, as for
    top_score and the oracle).

    Args:
        checkpoint: a file written by :mod:`policies.alignment.train` (default: the shipped one).
        seed: rng seed for the point sampling (``reset(seed)`` reseeds).
        threads: torch threads used during ``act`` (1 is fastest for one decision and leaves the other
            core to the simulator); None keeps torch's setting.
        name: the policy's name in records (``a2`` = behaviour-cloned; ``ppo`` = trained by PPO).
        shape_grounding: where the colour match of a place reference is kept on the same-coloured
            object whose shape fits its name (:func:`ground_clause`): ``"all"`` (default) for every
            coloured reference, ``"unseen"`` for references that are not seen labels, ``"off"``: the
            colour match alone (an ablation).
        clear_way: in grasp phases, when the network rates a top-down probe grasp somewhere in the
            cloud (:meth:`probe`) more than :data:`CLEAR_WAY_MARGIN` logits above every allowed
            proposal — the named object is where no proposal is, e.g. a marker lying flat between
            neighbours, which gets no collision-free grasp until one of them is gone — choose the
            allowed proposal nearest to that point (3-D), so what is in the way is lifted first; the
            oracle's rule (:class:`policies.heuristic.OraclePolicy`), from what the network sees
            instead of the privileged targets. False: always the best logit (the ablation).
    """

    name = "a2"
    privileged = False

    def __init__(self, checkpoint: str | Path | None = None, seed: int | None = None, threads: int | None = 1,
                 name: str = "a2", shape_grounding: str = DEFAULT_SHAPE_GROUNDING, clear_way: bool = True):
        if shape_grounding not in SHAPE_GROUNDING_MODES:
            raise ValueError(f"shape_grounding: expected {SHAPE_GROUNDING_MODES}, got {shape_grounding!r}")
        self.name = name
        self.shape_grounding = shape_grounding
        self.clear_way = bool(clear_way)
        self.net, self.config, self.meta = load_checkpoint(checkpoint)
        self.num_points = int(self.config["num_points"])
        self.threads = threads
        self.rng = np.random.default_rng(seed)
        self.memory = FailedGraspMemory()

    def reset(self, seed: int | None = None) -> None:
        self.memory.reset()
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    def scene_inputs(self, obs: dict[str, Any], phase: str = "grasp", region=None) -> list[np.ndarray]:
        """The network's scene inputs for one decision: [points (M, 6), point mask (M,), instruction
        (384,), colour (M, 2)] — ``num_points`` cloud points sampled with the policy's rng (inside
        ``region``), and the clause of ``phase`` grounded on them (:meth:`logits` explains)."""
        points, point_mask = sample_scene_points(obs, self.num_points, self.rng, region=region)
        text = instruction_for_phase(obs["instruction"], phase)
        instruction, colour = ground_clause(text, obs, points, point_mask, self.shape_grounding)
        return [points, point_mask, instruction, colour]

    def score(self, proposals: GraspSet, scene: list[np.ndarray]) -> np.ndarray:
        """(K,) float64 logits of ``proposals`` for the :meth:`scene_inputs` ``scene``."""
        x = [torch.from_numpy(proposal_features(proposals))[None], torch.ones(1, len(proposals)),
             *(torch.from_numpy(a)[None] for a in scene)]
        with compute_threads(self.threads), torch.no_grad():
            return self.net(*x)[0].double().numpy()

    def logits(self, obs: dict[str, Any], proposals: GraspSet, phase: str = "grasp", region=None) -> np.ndarray:
        """(K,) float64 logits of the proposals for this observation (higher = preferred).

        The network sees the instruction's clause for ``phase`` (pick-n-place instructions join a
        pick and a place clause: :func:`graspenvs.language.instruction_for_phase`), as its MiniLM
        embedding projected onto the seen sentences, and each point's match to the clause's colour
        name (:mod:`grasp_models.language.grounding`; both cached per distinct clause); for a coloured
        place reference, the colour match stays on the same-coloured object whose shape fits the name
        (:func:`ground_clause`).
        """
        return self.score(proposals, self.scene_inputs(obs, phase, region))

    def probe(self, proposals: GraspSet, scene: list[np.ndarray]) -> tuple[np.ndarray, float]:
        """Where the network sees the named object: ((3,) world position, m; logit) of the best of the
        top-down probe grasps at every :data:`PROBE_STRIDE`-th sampled point of ``scene`` (opening
        :data:`PROBE_WIDTH`, score the proposals' median, so only where it stands differs)."""
        points, mask = scene[0], scene[1]
        at = points[np.flatnonzero(mask > 0)[::PROBE_STRIDE], :3].astype(np.float64)
        median = float(np.median(np.nan_to_num(proposals.scores))) if len(proposals) else 0.0
        probes = GraspSet(at, np.tile(PROBE_QUAT_WXYZ, (len(at), 1)), np.full(len(at), PROBE_WIDTH),
                          np.full(len(at), median))
        logits = self.score(probes, scene)
        best = int(np.argmax(logits))
        return at[best], float(logits[best])

    def act(self, obs: dict[str, Any], proposals: GraspSet, info: dict[str, Any]) -> int:
        phase = info.get("phase", "grasp")
        scene = self.scene_inputs(obs, phase, region=phase_region(info))
        logits = self.score(proposals, scene)
        if phase == "place":
            return int(np.argmax(logits))
        self.memory.update(info)
        allowed = self.memory.allowed(proposals)
        choice = int(np.argmax(np.where(allowed, logits, -np.inf)))
        if self.clear_way and np.any(scene[1] > 0):
            at, best = self.probe(proposals, scene)
            if best - logits[choice] > CLEAR_WAY_MARGIN:
                # the named object has no proposal the network believes in: lift its nearest neighbour
                dist = np.linalg.norm(proposals.positions - at, axis=1)
                choice = int(np.argmin(np.where(allowed, dist, np.inf)))
        return self.memory.chose(proposals, choice)
