"""Proposers by name, for the CLI, the rollout workers and the benches.

| name | what it proposes |
|---|---|
| ``diffusion`` | the diffusion model's samples (its K = ``candidates`` raw proposals) → constraint filter → grasp evaluator → objects whose best grasp scores < ``RESAMPLE_BELOW`` sampled again → genetic refinement → score floor ``MIN_SCORE`` → object-balanced NMS (:class:`~grasp_models.refined.EvaluatedProposer`) |
| ``diffusion-raw`` | the diffusion model alone, ranked by its own quality head (:class:`~grasp_models.diffusion.proposer.DiffusionProposer`) |
| ``diffusion-lang`` | the language-conditioned diffusion model (after LGrasp6D: instruction-conditioned, negative-prompt guidance ``guidance`` w = 0.5), ranked by predicted quality × P(on an instructed object); needs the instruction (:class:`~grasp_models.diffusion.proposer.DiffusionProposer` with ``diffusion_lang_v1.pt``) |
| ``diffusion-lang+eval`` | ``diffusion-lang``'s samples through the ``diffusion`` composition (filter → evaluator → resampling of weak *likely-target* objects → GA → floor → NMS), ranked by evaluator score × the object's target probability |
| ``antipodal`` | the analytic antipodal sampler (:class:`~grasp_models.antipodal.AntipodalProposer`) |
| ``antipodal+eval`` | the antipodal sampler's grasps through the same filter → evaluator → refinement → floor → NMS (no resampling: the sampler cannot be aimed at objects) |
| ``liegrasp`` | LieGrasPFormer: one forward pass regresses an se(3) grasp and a quality per grasp point, approach refinement, NMS (:class:`~grasp_models.liegrasp.proposer.LieGraspProposer`) |
| ``liegrasp-pointnet`` | the same without the offset-attention blocks (the paper's plain PointNet++ ablation; its own checkpoint) |
| ``liegrasp+eval`` | LieGrasPFormer's grasps through the evaluator composition (no resampling) |

Any other proposer plugs in by import path (``"my_pkg.module:factory"``) or by an entry point of the
group ``graspenvs.proposers`` (:mod:`graspenvs.plugins`); it must satisfy
:class:`graspenvs.proposals.GraspProposer`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from graspenvs.plugins import PROPOSER_GROUP, names_with_plugins, resolve
from graspenvs.proposals import GraspProposer

DEFAULT_CANDIDATES = 128  # raw samples the composed proposers ask their base for
RESAMPLE_BELOW = {"diffusion-raw": 0.7, "diffusion-lang": 0.7}  # evaluator-guided resampling threshold per base (None: off)
# What evaluator="default" means per base: the base's own on-generator evaluator where one ships (GraspGen's
# pairing; grasp_models/evaluator/checkpoint.py), else the shared evaluator_v2.
OWN_EVALUATOR = {"diffusion-raw": "DIFFUSION_V2_EVALUATOR"}
# GeneticRefiner arguments a base's composition uses unless ``refiner=`` says otherwise: the diffusion
# composition turns each grasp about its approach (``yaw_steps_deg``), then towards a level closing axis,
# keeping the most-turned turn within ``level_tolerance`` of the best evaluator score (``level_steps_deg``),
# then towards a vertical approach about its closing axis (``pitch_steps_deg``), before the depth search.
# Yaw + pitch: unseen oracle pick rollouts, 375 paired episodes, 1.037 → 1.019 planning steps. Level
# (2026-12-20): pick-n-place unseen oracle, 60 episodes, 51 → 57 successes (the analytic sampler 60:
# tilted closing lines let a carried object swing); pick unseen 375 episodes 100 % at 1.013 → 1.008 steps
# (the analytic sampler 1.016); docs/results.md. The other compositions keep the plain refiner their
# figures were measured with.
OWN_REFINER = {"diffusion-raw": {"yaw_steps_deg": (-45.0, -22.5, 22.5, 45.0), "level_steps_deg": (5.0, 10.0, 15.0),
                                 "pitch_steps_deg": (10.0, 20.0, 30.0), "level_tolerance": 0.05}}
MIN_SCORE = 0.3  # evaluator score below which the composed proposers offer no grasp (best 8 always kept)
# The proposer of the CLI, the Table-4 matrix and the default job: the composed diffusion proposer. Since
# 2026-12-18 it is ahead of or level with (within noise) every other shipped proposer in the oracle pick rollouts (same code,
# 15 runs per case: seen 99.3 % / 1.79 planning steps, analytic 96.7 % / 1.93, antipodal+eval 99.3 % / 1.85;
# unseen 100 % / 1.05, analytic and antipodal+eval 100 % / 1.03) and the learned a2 policy does best with
# it (seen 98.7 % / 1.84 vs 96.0 % / 2.13 with analytic proposals; docs/results.md). Since the later
# 2026-12-18 switch to diffusion_v2 + evaluator_v4 and the yaw and pitch searches it is level or ahead on
# the planning steps too (seen 1.83 vs the analytic 1.93; unseen, 375 paired episodes: 1.019 vs 1.016,
# Wilcoxon p = 0.80, 7 retries vs 6) and ahead in seen success (99.3 % vs 96.7 %). With the level search
# (2026-12-20): pick unseen 100 % / 1.008 vs 1.016, seen 99.3 % / 1.83 vs 96.7 % / 1.93; pick-n-place seen
# 79.2 % vs 73.3 %, unseen 57 vs 60 of 60. It costs ~3x the analytic sampler's time per call.
DEFAULT_PROPOSER = "diffusion"


def _antipodal(**kwargs: Any):
    from grasp_models.antipodal import AntipodalProposer

    return AntipodalProposer(**kwargs)


def _diffusion_raw(**kwargs: Any):
    from grasp_models.diffusion.proposer import DiffusionProposer

    return DiffusionProposer(**kwargs)


def _diffusion_lang(**kwargs: Any):
    from grasp_models.diffusion.checkpoint import LANG_CHECKPOINT
    from grasp_models.diffusion.proposer import DiffusionProposer

    return DiffusionProposer(**{"checkpoint": LANG_CHECKPOINT, **kwargs})


def _liegrasp(**kwargs: Any):
    from grasp_models.liegrasp.proposer import LieGraspProposer

    return LieGraspProposer(**kwargs)


def _liegrasp_pointnet(**kwargs: Any):
    from grasp_models.liegrasp.checkpoint import POINTNET_CHECKPOINT
    from grasp_models.liegrasp.proposer import LieGraspProposer

    return LieGraspProposer(**{"checkpoint": POINTNET_CHECKPOINT, **kwargs})


def _evaluated(base_name: str):
    def make(num_grasps: int = 64, *, candidates: int = DEFAULT_CANDIDATES, evaluator: Any = "default",
             refine: bool = True, refiner: dict | None = None, constraints: dict | None = None,
             base: dict | None = None, resample_below: float | None = RESAMPLE_BELOW.get(base_name),
             min_score: float | None = MIN_SCORE,
             seed: int = 0, threads: int | None = 1, **nms: Any):
        from grasp_models.constraints import GraspConstraints
        from grasp_models.refined import EvaluatedProposer, GeneticRefiner

        b = PROPOSERS[base_name](num_grasps=max(int(candidates), int(num_grasps)), seed=seed, **(base or {}))
        if isinstance(evaluator, str) and evaluator == "default" and base_name in OWN_EVALUATOR:
            from grasp_models.evaluator import checkpoint

            evaluator = getattr(checkpoint, OWN_EVALUATOR[base_name])
        return EvaluatedProposer(b, evaluator, GraspConstraints(**(constraints or {})),
                                 GeneticRefiner(**{**OWN_REFINER.get(base_name, {}), **(refiner or {})}) if refine else None,
                                 num_grasps=num_grasps,
                                 resample_below=resample_below, min_score=min_score, seed=seed, threads=threads, **nms)

    return make


PROPOSERS = {"antipodal": _antipodal, "diffusion-raw": _diffusion_raw, "diffusion": _evaluated("diffusion-raw"),
             "diffusion-lang": _diffusion_lang, "diffusion-lang+eval": _evaluated("diffusion-lang"),
             "antipodal+eval": _evaluated("antipodal"), "liegrasp": _liegrasp,
             "liegrasp-pointnet": _liegrasp_pointnet, "liegrasp+eval": _evaluated("liegrasp")}
PROPOSER_NAMES = tuple(PROPOSERS)


def make_place_proposer(**kwargs: Any):
    """The place-candidate proposer (privileged, A²-style); ``kwargs`` go to its constructor."""
    from grasp_models.place_proposer import PlaceProposer

    return PlaceProposer(**kwargs)


def proposer_names() -> tuple[str, ...]:
    """The built-in names and the installed ``graspenvs.proposers`` entry points."""
    return names_with_plugins(PROPOSER_NAMES, PROPOSER_GROUP)


def resolve_proposer(name: str) -> Callable[..., Any]:
    """The factory behind ``name`` (built-in, import path or entry point); ValueError if there is none."""
    return resolve(name, PROPOSERS, PROPOSER_GROUP, "proposer") or PROPOSERS[name]


def make_proposer(name: str, **kwargs: Any):
    """Build a grasp proposer by name (see the module table); ``kwargs`` go to its constructor.

    A plug-in (import path or entry point) is called with ``kwargs`` and must return an object with
    ``propose`` (:class:`~graspenvs.proposals.GraspProposer`), else ``TypeError``.

    ``diffusion-raw`` loads the shipped checkpoint ``grasp_models/checkpoints/diffusion_v2.pt`` unless
    ``checkpoint=`` names another file. The composed ``diffusion`` / ``antipodal+eval`` take
    ``num_grasps``, ``candidates`` (raw samples asked of the base; the diffusion base returns at most
    ~120 per call at its own NMS spacing — 116 on a 15-object scene for 128, 192 or 384 asked — so more
    needs ``base={"num_anchors": …, "nms_distance": …}``), ``evaluator`` (checkpoint path,
    ``"default"`` = ``grasp_models/checkpoints/evaluator_v4.pt`` for ``diffusion`` (its generator's own) and
    ``evaluator_v2.pt`` for the other compositions, or None to keep the base ranking),
    ``refine`` (False: no genetic refinement), ``refiner`` / ``constraints`` / ``base`` (dicts of
    :class:`GeneticRefiner` / :class:`GraspConstraints` / base-proposer arguments; ``refiner`` is laid over
    the base's ``OWN_REFINER`` entry, so ``refiner={"yaw_steps_deg": (), "level_steps_deg": (),
    "pitch_steps_deg": ()}`` turns ``diffusion``'s yaw, level and pitch searches off),
    ``resample_below`` (None: no second sampling round),
    ``min_score`` (None: no floor), ``seed``, ``threads``; other keywords go to :class:`EvaluatedProposer`
    (e.g. ``balance_objects``, ``nms_distance``).
    """
    proposer = resolve_proposer(name)(**kwargs)
    if not isinstance(proposer, GraspProposer):
        raise TypeError(f"proposer {name!r} built a {type(proposer).__name__}, which has no propose(points, "
                        "segmentation=, rng=, colors=) method")
    return proposer
