"""Wall time of whole benchmark episodes (pick / place / pick-n-place), and where it goes.

Runs ``--episodes`` episodes of the committed cases of ``--task`` / ``--split`` through the evaluation's
rollout loop (``--policy``, the grasp proposer ``--proposer``, default the default one, and the place
candidates) and splits their time into exclusive parts (a part's time excludes the parts it calls):

* reset: scene rebuild, stored poses settled, the place task's scripted hold grasp (its camera
  captures counted under observation);
* observation: the camera captures and point clouds (ManiSkill's ``_get_obs_with_sensor_data``);
* proposer stages: diffusion sampling (encoder, DDIM, decoding, re-scoring), the diffusion model's
  filter, the constraint filter, the evaluator (crops, normals, network), the genetic refiner's own
  work, place candidates, and the rest of the proposer calls (NMS, object ids, bookkeeping);
* policy: ``policy.act``;
* primitive: the env step less its observation (IK, motion, hold check, park, settle);
* rest: the rollout loop's own bookkeeping.

The parts are timed by wrapping the methods by name (classes of the installed revision), so the same
script measures an older revision: ``.venv/bin/python bench/compare_revisions.py --base REV
bench/bench_episode.py --task pickplace``. Target: pick median ≤ 2 s.
Run: ``.venv/bin/python bench/bench_episode.py --task place [--episodes 10] [--proposer antipodal]``
"""

from __future__ import annotations

import argparse
import functools
import importlib
import statistics
import time
from collections import defaultdict

import gymnasium as gym

import graspenvs  # noqa: F401
from eval.rollout import EpisodeSpec, run_episode
from grasp_models.registry import DEFAULT_PROPOSER, make_place_proposer, make_proposer
from graspenvs.cases import ENV_IDS, SPLITS, load_cases
from policies import make_policy

# part → (module, class, method) wrapped; the order is the table's
PARTS = {
    "reset": [("graspenvs.tasks.clutter_base", "ClutterTableEnv", "reset")],
    "observation": [("mani_skill.envs.sapien_env", "BaseEnv", "_get_obs_with_sensor_data")],
    "diffusion sampling": [("grasp_models.diffusion.model", "DiffusionGraspModel", "sample"),
                           ("grasp_models.diffusion.model", "DiffusionGraspModel", "grasp_quality")],
    "diffusion filter": [("grasp_models.diffusion.proposer", "DiffusionProposer", "_filter")],
    "constraint filter": [("grasp_models.constraints", "GraspConstraints", "check")],
    "evaluator": [("grasp_models.evaluator.model", "GraspEvaluator", "score"),
                  ("grasp_models.evaluator.model", "GraspEvaluator", "cloud_features")],
    "genetic refiner (own)": [("grasp_models.genetic_refiner", "GeneticRefiner", "refine")],
    "place candidates": [("grasp_models.place_proposer", "PlaceProposer", "propose")],
    "proposer (rest)": [("graspenvs.proposals", None, "propose_for_phase"),
                        ("grasp_models.grasp_ops", None, "attribute_to_objects")],
    "policy": [],   # policy.act, wrapped on the instance
    "primitive": [("graspenvs.tasks.clutter_base", "ClutterTableEnv", "step")],
}


class ExclusiveTimer:
    """Wall time per part, each part's own: time spent in a nested wrapped call counts for that call's part."""

    def __init__(self) -> None:
        self.total: dict[str, float] = defaultdict(float)
        self._stack: list[list] = []  # [part, start, time of nested parts]

    def wrap(self, fn, part: str):
        @functools.wraps(fn)
        def timed(*args, **kwargs):
            frame = [part, time.perf_counter(), 0.0]
            self._stack.append(frame)
            try:
                return fn(*args, **kwargs)
            finally:
                self._stack.pop()
                spent = time.perf_counter() - frame[1]
                self.total[part] += spent - frame[2]
                if self._stack:
                    self._stack[-1][2] += spent
        return timed

    def install(self) -> None:
        for part, targets in PARTS.items():
            for module, cls, name in targets:
                try:
                    owner = importlib.import_module(module)
                    owner = getattr(owner, cls) if cls else owner
                    fn = getattr(owner, name)
                except (ImportError, AttributeError):
                    continue  # not in this revision
                setattr(owner, name, self.wrap(fn, part))
                if cls is None:  # module functions are also bound by name where they were imported
                    for user in ("eval.rollout",):
                        mod = importlib.import_module(user)
                        if getattr(mod, name, None) is fn:
                            setattr(mod, name, getattr(owner, name))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", choices=sorted(ENV_IDS), default="pick")
    ap.add_argument("--split", choices=SPLITS, default="seen")
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--policy", default="oracle")
    ap.add_argument("--proposer", default=DEFAULT_PROPOSER)
    args = ap.parse_args()
    timer = ExclusiveTimer()
    timer.install()
    env = gym.make(ENV_IDS[args.task], split=args.split)
    proposer, place_proposer, policy = make_proposer(args.proposer), make_place_proposer(), make_policy(args.policy)
    policy.act = timer.wrap(policy.act, "policy")
    cases = load_cases(args.task, args.split)
    totals, parts, steps = [], [], []
    for e in range(args.episodes):
        case = cases[e % len(cases)]
        spec = EpisodeSpec(key=f"bench/{e}", task=args.task, split=args.split, case_id=case.case_id, run=e,
                           seed=1234 + e, scene=case.to_dict())
        timer.total.clear()
        t0 = time.perf_counter()
        rec = run_episode(env, proposer, policy, spec, args.policy, args.proposer, place_proposer)
        totals.append(time.perf_counter() - t0)
        parts.append({**timer.total, "rest": totals[-1] - sum(timer.total.values())})
        steps.append(len(rec["attempt_log"]))
    med = statistics.median
    print(f"{args.task} / {args.split}, proposer {args.proposer}, policy {args.policy}: episodes {len(totals)}, "
          f"steps per episode: median {med(steps)}")
    print(f"episode wall time: median {med(totals):.2f} s  mean {statistics.mean(totals):.2f} s  "
          f"max {max(totals):.2f} s")
    for name in [*PARTS, "rest"]:
        v = [p.get(name, 0.0) for p in parts]
        if any(v):
            print(f"  {name:24s}: mean {statistics.mean(v):.3f} s per episode ({sum(v) / sum(totals):.0%})")


if __name__ == "__main__":
    main()
