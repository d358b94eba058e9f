"""A base proposer's samples, filtered, scored by the learned evaluator, resampled, refined and ranked.

This is the DM-VLP-Grasp pipeline (sampling, a feasibility filter, genetic-algorithm refinement) with
the GraspGen-style learned evaluator (trained on the generator's own samples,
:mod:`grasp_models.evaluator`) as the fitness and the ranking. :class:`EvaluatedProposer` wraps a base
proposer:

1. the base proposer's grasps (the presets ask it for ``candidates`` of them);
2. :class:`~grasp_models.constraints.GraspConstraints` drops infeasible ones;
3. each survivor is scored by the evaluator (P(lift and hold)); with a segmentation, every object whose
   best grasp scores below ``resample_below`` (or that has none) is sampled again — the base is asked
   for grasps anchored on those objects only (a base whose ``propose`` takes ``anchor_objects``, i.e.
   the diffusion model) — and the new feasible grasps are scored and added (evaluator-guided resampling);
4. :class:`~grasp_models.genetic_refiner.GeneticRefiner` refines the ``population`` best, maximising the
   evaluator score under the constraints;
5. grasps the evaluator gives less than ``min_score`` are dropped (the best ``min_keep`` always stay);
6. greedy NMS on the evaluator score (object-balanced with a segmentation), top ``num_grasps``;
   ``scores`` are the evaluator's probabilities.

``evaluator=None`` keeps the base proposer's own ranking after the filter (the "+ filter" ablation);
``refiner=None`` skips step 4 (the "+ evaluator" ablation). Why the stages are as they are (the
measurements are in docs/results.md):

* **Resampling where the evaluator is unhappy, not everywhere.** More samples everywhere raise the
  share of objects with a good grasp, at the base's cost per sample; the evaluator's score says which
  objects need them, so only those are sampled again.
* **A score floor.** Spreading the K slots over the objects also hands slots to grasps the evaluator
  rates near zero, and a policy that does not weigh the score (e.g. ``a2``, trained on analytic
  proposals) then picks them; below ``min_score`` a grasp is not offered.
* **Every object gets a share.** The refinement's population and the final NMS take at most
  ⌈n / #objects⌉ grasps per object first (:func:`~grasp_models.grasp_ops.grasp_nms` with the majority
  object ids): the instruction, not the proposer, picks the object, and a ranking by score alone
  spends the K slots on the two or three easiest objects.
* **One crop order per call.** All evaluator calls of one ``propose`` use the same random order of
  the cloud, so a child and its parent are judged on the same points (less winner's-curse noise).
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from grasp_models.constraints import GraspConstraints
from grasp_models.genetic_refiner import GeneticRefiner
from grasp_models.grasp_ops import grasp_nms, majority_object_ids
from grasp_models.pointcloud import above_table, validate_points
from graspenvs.grasp_set import GraspSet
from graspenvs.threads import compute_threads

if TYPE_CHECKING:
    from grasp_models.evaluator.model import GraspEvaluator


class EvaluatedProposer:
    """A base proposer's samples, filtered, refined and ranked by the grasp evaluator (module docstring).

    The defaults are the bare composition (no refinement, no resampling, no score floor); the
    registered compositions' values are the presets of :mod:`grasp_models.presets`.

    Args:
        base: any proposer with ``propose(points, normals=, segmentation=, rng=, colors=)``; it should
            return more than ``num_grasps`` grasps.
        evaluator: a :class:`~grasp_models.evaluator.model.GraspEvaluator`, or the path of an evaluator
            checkpoint (shipped: ``grasp_models.evaluator.checkpoint.EVALUATOR_V2`` / ``EVALUATOR_V4``);
            None keeps the base proposer's ranking.
        constraints: the feasibility filter (default :class:`GraspConstraints`).
        refiner: a :class:`GeneticRefiner` (needs an evaluator) or None.
        num_grasps: K, the most grasps returned.
        nms_distance, nms_angle_deg: duplicate suppression on the final ranking (m, degrees).
        resample_below: evaluator score under which an object's grasps count as poor and the base is
            asked again for grasps on it (step 3); None: no resampling. Needs a segmentation, an
            evaluator and a base whose ``propose`` takes ``anchor_objects``.
        min_object_points: cloud points an object needs to count for resampling.
        min_score, min_keep: evaluator scores below ``min_score`` are dropped, but never the ``min_keep``
            best grasps (step 5); ``min_score=None`` keeps all.
        balance_objects: with a segmentation, the final NMS first gives each object ⌈K / #objects⌉ of the
            K slots (:func:`~grasp_models.grasp_ops.grasp_nms`), so an instructed object with
            lower-scored grasps still gets proposals; False: plain NMS by score. Default (None): True,
            False for a language-conditioned base.
        seed: seed of the default rng; threads: torch intra-op and numpy BLAS threads while proposing
            (None: leave them).

    A **language-conditioned base** (``base.uses_instruction``, e.g. ``diffusion-lang``) gets the
    instruction (``propose(..., instruction=)``) and reports each object's target probability
    (``base.last_object_target``); then the refinement's population, the resampled objects (only
    objects at least half as likely to be a target as the likeliest) and the final ranking use
    evaluator score × the grasp's object's target probability, and the returned scores are that
    product (≈ P(lifted) × P(an instructed object)), so ``top_score`` follows the instruction. The
    score floor still applies to the evaluator score alone.
    """

    def __init__(self, base, evaluator: GraspEvaluator | str | Path | None, constraints: GraspConstraints | None = None,
                 refiner: GeneticRefiner | None = None, num_grasps: int = 64, nms_distance: float = 0.01,
                 nms_angle_deg: float = 20.0, resample_below: float | None = None, min_object_points: int = 30,
                 min_score: float | None = None, min_keep: int = 8,
                 balance_objects: bool | None = None, seed: int = 0, threads: int | None = 1) -> None:
        if num_grasps < 1:
            raise ValueError(f"num_grasps must be ≥ 1, got {num_grasps}")
        self.evaluator_checkpoint = Path(evaluator) if isinstance(evaluator, (str, Path)) else None
        if self.evaluator_checkpoint is not None:
            from grasp_models.evaluator.checkpoint import load_evaluator

            evaluator = load_evaluator(self.evaluator_checkpoint)[0]
        if refiner is not None and evaluator is None:
            raise ValueError("genetic refinement maximises the evaluator score: give an evaluator")
        self.base, self.evaluator, self.refiner = base, evaluator, refiner
        self.constraints = constraints or GraspConstraints()
        self.num_grasps = int(num_grasps)
        self.nms_distance, self.nms_angle_deg = float(nms_distance), float(nms_angle_deg)
        self.nms_cos = float(np.cos(np.deg2rad(nms_angle_deg)))
        self.seed, self.threads = int(seed), threads
        self.uses_instruction = bool(getattr(base, "uses_instruction", False))
        self.balance_objects = (not self.uses_instruction) if balance_objects is None else bool(balance_objects)
        self.resample_below = None if resample_below is None else float(resample_below)
        self.min_object_points = int(min_object_points)
        self.min_score = None if min_score is None else float(min_score)
        self.min_keep = int(min_keep)
        self._can_focus = "anchor_objects" in inspect.signature(base.propose).parameters
        self.last_stats: dict[str, int] = {}
        self.last_object_target: dict[int, float] = {}  # the weights of the last call (language bases)

    def propose(self, points: np.ndarray, normals: np.ndarray | None = None,
                segmentation: np.ndarray | None = None, rng: np.random.Generator | None = None,
                colors: np.ndarray | None = None, instruction: str | None = None) -> GraspSet:
        """Up to ``num_grasps`` feasible grasps sorted by evaluator score (world frame, as the base's;
        × target probability for a language-conditioned base, which needs ``instruction``).

        ``last_stats`` afterwards holds the counts of each stage (base samples, feasible, returned).
        """
        with compute_threads(self.threads):
            return self._propose(points, normals, segmentation, rng, colors, instruction)

    def _propose(self, points: np.ndarray, normals: np.ndarray | None, segmentation: np.ndarray | None,
                 rng: np.random.Generator | None, colors: np.ndarray | None, instruction: str | None) -> GraspSet:
        pts = validate_points(points)
        rng = np.random.default_rng(self.seed) if rng is None else rng
        seg = None if segmentation is None else np.asarray(segmentation)
        cloud = self.constraints.cloud(pts)

        def feasible(g: GraspSet) -> tuple[np.ndarray, ...]:
            ok = self.constraints.check(cloud, g.positions, g.rotations, g.widths).passed
            pos, rot, width = g.positions[ok].copy(), g.rotations[ok].copy(), g.widths[ok].astype(np.float64)
            # Object ids by this proposer's one rule (majority of the object points between the pads),
            # whatever the base's own; computed once per grasp and carried through the stages.
            return pos, rot, width, g.scores[ok].astype(np.float64), majority_object_ids(pts, seg, pos, rot, width)

        lang = {"instruction": instruction} if self.uses_instruction else {}
        g = self.base.propose(pts, normals=normals, segmentation=seg, rng=rng, colors=colors, **lang)
        target = dict(self.base.last_object_target) if self.uses_instruction else {}
        self.last_object_target = target

        def weight(object_ids: np.ndarray) -> np.ndarray:
            """Target probability of each grasp's object (1 for an unconditioned base)."""
            if not self.uses_instruction:
                return np.ones(len(object_ids))
            return np.array([target.get(int(o), 0.0) for o in object_ids])

        pos, rot, width, score, ids = feasible(g)
        self.last_stats = {"base": len(g), "feasible": len(pos)}
        resample = (self.resample_below is not None and self._can_focus and seg is not None
                    and self.evaluator is not None)
        if self.evaluator is not None and (len(pos) or resample):
            crop_seed = int(rng.integers(0, 2**63))
            extra = self.evaluator.cloud_features(cloud)

            def fitness(p, r, w):
                return self.evaluator.score(cloud, p, r, w, np.random.default_rng(crop_seed), extra)

            score = fitness(pos, rot, width) if len(pos) else np.zeros(0)
            if resample:
                weak = self._weak_objects(pts, seg, ids, score)
                if self.uses_instruction and len(weak):
                    weak = weak[weight(weak) >= 0.5 * max(target.values(), default=0.0)]
                self.last_stats["resampled_objects"] = len(weak)
                if len(weak):
                    g2 = self.base.propose(pts, normals=normals, segmentation=seg, rng=rng, colors=colors,
                                           anchor_objects=weak, **lang)
                    p2, r2, w2, _, i2 = feasible(g2)
                    self.last_stats["resampled_feasible"] = len(p2)
                    if len(p2):
                        pos, rot = np.concatenate([pos, p2]), np.concatenate([rot, r2])
                        width, score = np.concatenate([width, w2]), np.concatenate([score, fitness(p2, r2, w2)])
                        ids = np.concatenate([ids, i2])
            if self.refiner is not None and len(pos):
                # The population: the best-scored grasps, spread over the objects like the final NMS
                # (distance 0: nothing is a duplicate here), so weak objects' grasps get refined too.
                groups = ids if self.balance_objects and seg is not None else None
                top = grasp_nms(pos, rot, score * weight(ids), self.refiner.population, 0.0, 1.0, groups)
                rest = np.setdiff1d(np.arange(len(pos)), top)
                p2, r2, w2, s2, ga = self.refiner.refine(fitness, self.constraints, cloud, pos[top], rot[top],
                                                     width[top], score[top], rng)
                pos, rot = np.concatenate([p2, pos[rest]]), np.concatenate([r2, rot[rest]])
                width, score = np.concatenate([w2, width[rest]]), np.concatenate([s2, score[rest]])
                ids = np.concatenate([majority_object_ids(pts, seg, p2, r2, w2), ids[rest]])
                self.last_stats.update(ga)
        if self.min_score is not None and self.evaluator is not None and len(score) > self.min_keep:
            keep = score >= min(self.min_score, np.sort(score)[-self.min_keep])
            pos, rot, width, score, ids = pos[keep], rot[keep], width[keep], score[keep], ids[keep]
        score = score * weight(ids)
        sel = grasp_nms(pos, rot, score, self.num_grasps, self.nms_distance, self.nms_cos,
                        ids if self.balance_objects and seg is not None else None)
        self.last_stats["returned"] = len(sel)
        return GraspSet.from_matrices(pos[sel], rot[sel], width[sel], score[sel], ids[sel])

    def _weak_objects(self, pts: np.ndarray, seg: np.ndarray, ids: np.ndarray, score: np.ndarray) -> np.ndarray:
        """Ids of the objects (≥ ``min_object_points`` points above the table) whose best scored grasp is
        below ``resample_below``, or that have none; ``ids`` (K,) are the grasps' object ids."""
        above = above_table(pts)
        objects, counts = np.unique(seg[above & (seg >= 0)], return_counts=True)
        objects = objects[counts >= self.min_object_points]
        best = np.array([score[ids == o].max() if np.any(ids == o) else -np.inf for o in objects])
        return objects[best < self.resample_below]
