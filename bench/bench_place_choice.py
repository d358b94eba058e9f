"""The place clause's grounding on its own: the share of ``a2`` place decisions on an acceptable reference.

For each case of a split and each run (env seed ``--seed + run``, as ``graspenvs-eval`` seeds runs),
the env resets to the case; in pick-n-place the privileged oracle picks (with ``--proposer``'s grasps)
until the place phase starts, so every variant decides in the same state. Each variant of the
alignment policy's place half then chooses among the same place proposals, and the choice is
*right* when it fits the instruction (:func:`eval.rollout.place_choice`: a candidate of the
relation's kind on a valid reference, or a free spot for an out-region relation). No place is
executed: this measures the choice, not the primitive. Episodes whose oracle pick phase ends the
episode (no target lifted) are counted apart. A second figure, *aimed*, is geometric: for an
out-region relation, the chosen spot lies within ``NEAR_MAX_CENTRE`` (m) of a reference's footprint
(seen in the cloud), whichever object the candidate was made for — the verdict judges the landed
object's distance, not the candidate's object, so a ring spot of a neighbour can still be "near" the
reference; in-region choices count as for *right*.

With ``--fresh N`` the scenes are instead N fresh random piles of **seen** objects (env seeds
``--fresh-seed + i``, never benchmark cases): training-distribution scenes, fair to tune on, with
the seen labels' same-coloured distractors the validation split's stand-ins rarely have.

Variants are values of :class:`policies.alignment.policy.AlignmentPolicy`'s ``shape_grounding``
(``all``: the shipped default, every coloured reference; ``unseen``: only references that are not
seen labels; ``off``: colour match alone), for each of ``--checkpoints`` (default: the shipped one).

Run: ``.venv/bin/python bench/bench_place_choice.py [--task pickplace|place] [--split val] [--runs 1]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from graspenvs.cases import SPLITS, TUNING_SPLIT


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", default="pickplace", choices=("pickplace", "place"))
    ap.add_argument("--split", default=TUNING_SPLIT, choices=SPLITS,
                    help="val (default) while choosing; seen / unseen only to report")
    ap.add_argument("--runs", type=int, default=1, help="runs per case (seeds --seed … --seed + runs − 1)")
    ap.add_argument("--seed", type=int, default=1234)
    ap.add_argument("--fresh", type=int, default=0, help="N fresh seen-object scenes instead of the split's cases")
    ap.add_argument("--fresh-seed", type=int, default=1_500_000,
                    help="env seed of the first fresh scene (never a benchmark or val seed)")
    ap.add_argument("--proposer", default="diffusion", help="grasp proposer of the oracle's pick phase")
    ap.add_argument("--variants", nargs="+", default=["all"], help="shape_grounding values to compare")
    ap.add_argument("--checkpoints", nargs="+", default=[None],
                    help="alignment checkpoints to compare, each alone (default: the shipped a2, "
                         "whose place decisions mix alignment_v1.pt with alignment_place_v2.pt)")
    args = ap.parse_args()

    import gymnasium as gym

    import graspenvs  # noqa: F401  (registers the env ids)
    from eval.rollout import place_choice
    from grasp_models.place_proposer import NEAR_MAX_CENTRE
    from grasp_models.registry import make_place_proposer, make_proposer
    from graspenvs.cases import CASE_SEED_BASE, ENV_IDS, load_cases
    from graspenvs.proposals import propose_for_phase
    from graspenvs.relations import Footprint
    from graspenvs.threads import limit_blas_threads
    from policies.alignment.checkpoint import PLACE_CHECKPOINT
    from policies.alignment.data import oracle_pick_until_place
    from policies.alignment.policy import AlignmentPolicy

    limit_blas_threads(1)
    env = gym.make(ENV_IDS[args.task])
    proposer = make_proposer(args.proposer) if args.task == "pickplace" else None
    place_proposer = make_place_proposer()
    # the shipped one: a2's place decisions (alignment_v1.pt mixed with PLACE_CHECKPOINT); a given file alone
    variants = {(v if len(args.checkpoints) == 1 else f"{v} {c or 'shipped'}"):
                AlignmentPolicy(c, shape_grounding=v, place_checkpoint=PLACE_CHECKPOINT if c is None else None)
                for c in args.checkpoints for v in args.variants}
    right = {v: [] for v in variants}
    aimed = {v: [] for v in variants}
    no_place = 0
    t0 = time.perf_counter()
    rows = []
    if args.fresh:
        clash = [k for k, base in CASE_SEED_BASE.items() if args.fresh_seed < base + 1000 and base < args.fresh_seed + args.fresh]
        if clash:
            raise SystemExit(f"--fresh-seed {args.fresh_seed} … would rebuild the cases of {clash}; choose seeds outside "
                             "graspenvs.cases.CASE_SEED_BASE's ranges")
        episodes = [(f"fresh_{args.fresh_seed + i}", args.fresh_seed + i, None) for i in range(args.fresh)]
    else:
        episodes = [(f"{c.case_id}/run{r:02d}", args.seed + r, c.to_dict())
                    for c in load_cases(args.task, args.split) for r in range(args.runs)]
    for key, seed, scene in episodes:
        obs, info = env.reset(seed=seed, options=None if scene is None else {"scene": scene})
        rng = np.random.default_rng(seed)
        state = oracle_pick_until_place(env, obs, info, seed, rng, proposer, place_proposer)
        if state is None:
            no_place += 1
            continue
        obs, info = state
        proposals = propose_for_phase(obs, info, proposer, place_proposer, rng, env.action_space, {})
        seg, pts = obs["segmentation"], obs["points"]
        footprints = [Footprint.of_vertices(pts[(seg == r) & (pts[:, 2] > 0.005)])
                      for r in info["reference_indices"] if np.count_nonzero(seg == r) >= 3]
        marks = []
        for name, policy in variants.items():
            policy.reset(seed + 1)  # as PhasePolicy seeds its place half
            choice = policy.act(obs, proposals, info)
            ok = place_choice(proposals, choice, info)["chosen_right"]
            near = any(f.signed_distance(proposals.positions[choice, :2]) <= NEAR_MAX_CENTRE for f in footprints)
            right[name].append(ok)
            aimed[name].append(near if info["relation_region"] == "out" else ok)
            marks.append(("R" if ok else "w") + ("a" if aimed[name][-1] else "-"))
        rows.append(f"{key}  {' '.join(marks)}  {info['instruction']!r}")
    env.close()
    print("\n".join(rows))
    n = len(next(iter(right.values())))
    where = f"{args.fresh} fresh seen scenes" if args.fresh else f"{args.split} cases × {args.runs} runs"
    print(f"\n{args.task}, {where}: {n} place decisions ({no_place} episodes ended before the place phase), "
          f"{time.perf_counter() - t0:.0f} s")
    for name, marks in right.items():
        print(f"  shape_grounding={name:20s} right {sum(marks):3d} / {n}  ({100 * sum(marks) / max(n, 1):.1f} %)   "
              f"aimed {sum(aimed[name]):3d} / {n}  ({100 * sum(aimed[name]) / max(n, 1):.1f} %)")
    if len(variants) == 2:
        (na, a), (nb, b) = ((k, np.array(m, bool)) for k, m in right.items())
        print(f"  discordant pairs: only {na!r} right {int((a & ~b).sum())}, only {nb!r} right {int((~a & b).sum())}")


if __name__ == "__main__":
    main()
