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


def check_shape_grounding(mode: str) -> None:
    """ValueError unless ``mode`` is one of :data:`SHAPE_GROUNDING_MODES`."""
    if mode not in SHAPE_GROUNDING_MODES:
        raise ValueError(f"shape_grounding: expected {SHAPE_GROUNDING_MODES}, got {mode!r}")


def ground_clause(text: str, obs: dict[str, Any], points: np.ndarray, point_mask: np.ndarray,
                  shape_grounding: str = DEFAULT_SHAPE_GROUNDING) -> tuple[np.ndarray, np.ndarray]:
    """The network's language inputs for the clause ``text``: (instruction (384,), colour (M, 2)) of the
    sampled ``points`` (M, 6), as the policy and the RL observation (:mod:`policies.rl.observation`) feed
    them. ``shape_grounding`` (:data:`SHAPE_GROUNDING_MODES`): where the colour match of a coloured place
    reference is kept on the same-coloured object whose shape fits its name
    (:func:`~grasp_models.language.shape_grounding.disambiguate_reference`) — ``"all"`` for every one,
    ``"unseen"`` only for references that are not seen labels, ``"off"`` never (the colour match alone)."""
    check_shape_grounding(shape_grounding)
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
        place_checkpoint: a second network for place decisions: a place decision's logits are then the
            mean of the two networks' log-probabilities (softmax over the candidates) on the same inputs;
            grasp decisions use ``checkpoint``'s network alone. ``make_policy("a2")`` passes
            :data:`~policies.alignment.checkpoint.PLACE_CHECKPOINT` (docs/models.md, "Place decisions of
            two networks").
    """

    name = "a2"
    privileged = False

    def __init__(self, checkpoint: str | Path | None = None, seed: int | None = None, threads: int | None = 1,
                 name: str = "a2", shape_grounding: str = DEFAULT_SHAPE_GROUNDING,
                 place_checkpoint: str | Path | None = None):
        check_shape_grounding(shape_grounding)
        self.name = name
        self.shape_grounding = shape_grounding
        self.net, self.config, self.meta = load_checkpoint(checkpoint)
        self.place_net = None
        if place_checkpoint is not None:
            self.place_net, place_config, _ = load_checkpoint(place_checkpoint)
            if int(place_config["num_points"]) != int(self.config["num_points"]):
                raise ValueError(f"{place_checkpoint}: samples {place_config['num_points']} points, the grasp "
                                 f"network {self.config['num_points']}; both phases share one point sample")
        self.num_points = int(self.config["num_points"])
        self.threads = threads
        self.rng = np.random.default_rng(seed)
        self.memory = FailedGraspMemory()

    def reset(self, seed: int | None = None) -> None:
        self.memory.reset()
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    def logits(self, obs: dict[str, Any], proposals: GraspSet, phase: str = "grasp", region=None) -> np.ndarray:
        """(K,) float64 logits of the proposals for this observation (higher = preferred).

        The network sees the instruction's clause for ``phase`` (pick-n-place instructions join a
        pick and a place clause: :func:`graspenvs.language.instruction_for_phase`), as its MiniLM
        embedding projected onto the seen sentences, and each point's match to the clause's colour
        name (:mod:`grasp_models.language.grounding`; both cached per distinct clause); for a coloured
        place reference, the colour match stays on the same-coloured object whose shape fits the name
        (:func:`ground_clause`).
        """
        points, point_mask = sample_scene_points(obs, self.num_points, self.rng, region=region)
        text = instruction_for_phase(obs["instruction"], phase)
        instruction, colour = ground_clause(text, obs, points, point_mask, self.shape_grounding)
        x = [torch.from_numpy(proposal_features(proposals))[None], torch.ones(1, len(proposals)),
             torch.from_numpy(points)[None], torch.from_numpy(point_mask)[None],
             torch.from_numpy(instruction)[None], torch.from_numpy(colour)[None]]
        with compute_threads(self.threads), torch.no_grad():
            logits = self.net(*x)[0].double()
            if phase == "place" and self.place_net is not None:  # mean log-probability of the two networks
                logits = 0.5 * (torch.log_softmax(logits, 0) + torch.log_softmax(self.place_net(*x)[0].double(), 0))
            return logits.numpy()

    def act(self, obs: dict[str, Any], proposals: GraspSet, info: dict[str, Any]) -> int:
        phase = info.get("phase", "grasp")
        logits = self.logits(obs, proposals, phase, region=phase_region(info))
        if phase == "place":
            return int(np.argmax(logits))
        self.memory.update(info)
        allowed = self.memory.allowed(proposals)
        return self.memory.chose(proposals, int(np.argmax(np.where(allowed, logits, -np.inf))))
