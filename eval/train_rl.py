"""PPO on grasp proposals as action primitives — one readable script, every hyperparameter a flag.

It lives in ``eval`` (the top layer) because it ends with the evaluation engine's held-out run; the
pieces it trains are in :mod:`policies.rl`.

What runs:

1. **Envs** — ``--n-envs`` simulator processes (``SubprocVecEnv``; one is in-process), each a
   ``ClutterPick-v0`` (or place / pick-n-place) scene of ``--num-objects`` seen objects inside
   :class:`graspenvs.proposal_wrapper.ProposalActionWrapper` (``Discrete(K)``: one action = one
   executed grasp attempt of the ``--proposer``'s K best proposals) and
   :class:`policies.rl.observation.GroundedProposals` (the instruction projected onto the seen
   sentences, a per-point colour match, an action mask without already-failed grasps). Worker ``i``
   plays scene seeds ``seed + i``, ``seed + i + n_envs``, … so a run reproduces and no two workers
   share a scene. Reward 1 when an acceptable target is lifted (the task's own), ≤ 8 attempts.
2. **Agent** — sb3-contrib ``MaskablePPO`` with :class:`policies.rl.network.ProposalSetPolicy`: the
   actor is the A²-style alignment network (one logit per proposal), the critic a second one pooled
   over the proposals. ``--init bc`` starts both from the behaviour-cloned checkpoint and keeps the
   actor frozen for ``--critic-warmup`` rollouts, so the first policy updates use a value function
   that has seen some returns; ``--init scratch`` starts from random weights.
3. **Evaluation on held-out scenes** — the greedy agent (``graspenvs-eval --policy ppo --checkpoint
   RUN/policy.pt``) and the baselines ``--baselines`` (random, top_score, the privileged oracle and
   the behaviour-cloned ``a2``) on the same ``--eval-episodes`` fresh scenes (seeds from
   ``--eval-seed``, never trained on), with the evaluation CLI (its records, resume and metrics).
   The baselines' results are shared between runs (``OUT/baselines/...``, resumed, not re-run).

Writes ``OUT/RUN_NAME/`` (``RUN_NAME`` = ``{task}_{init}_{UTC timestamp}`` unless ``--run-name``, so runs never
overwrite each other): ``hyperparameters.json``, ``learning_curve.csv`` (one row per training
episode), ``evaluation.json`` (held-out success rate and planning steps of the agent and every
baseline), ``learning_curve.png`` (training success and planning steps against env steps, the
held-out levels as lines), ``policy.pt`` (the actor, loadable by ``--policy ppo --checkpoint``) and
``ppo_model.zip`` (the whole SB3 model, to continue training). No PPO checkpoint ships: no run here
has beaten the behaviour-cloned ``a2`` (docs/results.md, "RL").

Run (2-core CPU, ≈ 0.3 s per env step with 2 workers)::

    python -m eval.train_rl --init scratch --total-steps 6000
    python -m eval.train_rl --init bc --total-steps 2000
"""

from __future__ import annotations

import argparse
import csv
import datetime as dt
import functools
import json
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from graspenvs.cases import ENV_IDS, OBJECTS_PER_SCENE, SPLITS

BASELINES = ("random", "top_score", "oracle", "a2")
HELD_OUT_FLAGS = ("eval_episodes", "eval_seed", "baselines")  # what --evaluate may replace
# Discount per attempt when --gamma is not given. Pick: 0, so the return of an attempt is 1 exactly
# when it lifts a target. With 0.95 a wrong choice's return still holds the discounted success of the
# later, mostly random attempts (random succeeds in two episodes of three), so the contrast between a
# right and a wrong choice is ~0.4 against the noise of a few hundred episodes; with 0 it is 1, and
# "each attempt succeeds" is also what the planning-steps metric asks (the runs that compared the two:
# docs/models.md, "PPO").
# Place / pick-n-place reward the place decision, so the grasp decision needs γ > 0 to get credit.
DEFAULT_GAMMA = {"pick": 0.0, "place": 0.95, "pickplace": 0.95}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    a = ap.add_argument
    a("--task", choices=sorted(ENV_IDS), default="pick", help="task whose proposals are the actions")
    a("--split", choices=SPLITS, default="seen", help="object split of the training and held-out scenes")
    a("--proposer", default="antipodal", help="grasp proposer (grasp_models.registry) giving the K actions")
    a("--init", choices=["scratch", "bc"], default="scratch",
      help="scratch: random weights; bc: actor and critic from --bc-checkpoint")
    a("--bc-checkpoint", default=None, help="alignment-policy checkpoint for --init bc (default: the shipped a2)")
    a("--total-steps", type=int, default=6000, help="PPO environment steps (= executed grasp attempts), all envs")
    a("--time-budget-min", type=float, default=None,
      help="stop training after this many minutes (at the next env step), whatever --total-steps says")
    a("--n-envs", type=int, default=2, help="simulator processes (2 on a 2-core CPU)")
    a("--n-steps", type=int, default=128, help="env steps per env between PPO updates (rollout = n_steps × n_envs)")
    a("--batch-size", type=int, default=64, help="PPO minibatch size")
    a("--n-epochs", type=int, default=4, help="PPO epochs over each rollout")
    a("--lr", type=float, default=3e-4, help="Adam learning rate (actor and critic)")
    a("--gamma", type=float, default=None,
      help="discount per attempt (default: 0 for pick — each attempt's return is its own outcome, see "
           "DEFAULT_GAMMA — and 0.95 for place / pick-n-place, whose reward comes at the place)")
    a("--gae-lambda", type=float, default=0.95, help="GAE λ (no effect with --gamma 0)")
    a("--clip-range", type=float, default=0.2, help="PPO ratio clip")
    a("--ent-coef", type=float, default=0.01, help="entropy bonus weight")
    a("--vf-coef", type=float, default=0.5, help="value-loss weight")
    a("--max-grad-norm", type=float, default=0.5, help="gradient clipping")
    a("--critic-warmup", type=int, default=None,
      help="rollouts with the actor frozen before it trains (default: 2 with --init bc, 0 from scratch)")
    a("--num-objects", type=int, default=None, help="objects per scene (default: the benchmark's for the task and split)")
    a("--num-proposals", type=int, default=64, help="K, the size of the action space")
    a("--num-points", type=int, default=512, help="cloud points in the observation")
    a("--seed", type=int, default=900000, help="scene seed of worker 0's first training episode; also PPO's seed")
    a("--eval-episodes", type=int, default=60, help="held-out fresh scenes for the agent and the baselines (0: skip)")
    a("--eval-seed", type=int, default=990000, help="scene seed of the first held-out episode")
    a("--baselines", nargs="*", default=list(BASELINES), help="policies evaluated on the held-out scenes")
    a("--window", type=int, default=50, help="training episodes in the learning curve's rolling mean")
    a("--threads", type=int, default=1, help="torch threads of the learner process")
    a("--out", default="results/rl", help="parent folder of the run folder")
    a("--run-name", default=None, help="run folder name (default: {task}_{init}_{UTC timestamp})")
    a("--evaluate", default=None, metavar="RUN",
      help="no training: evaluate the finished run folder RUN (its hyperparameters.json, policy.pt and "
           "learning_curve.csv) on the held-out scenes and redraw its plot; --eval-episodes, --eval-seed and "
           "--baselines given with it replace the run's own (another held-out set: its results go to "
           "RUN/eval_ppo_seed{S}_n{N}/ and RUN/evaluation_seed{S}_n{N}.json, the run's own files stay)")
    args = ap.parse_args(argv)
    if args.gamma is None:  # the task's discount (every caller of parse_args gets it: the trainer, the RL bench)
        args.gamma = DEFAULT_GAMMA[args.task]
    return args


# ---------------------------------------------------------------------------- 1. envs
def make_env(task: str, split: str, proposer: str, num_objects: int, num_proposals: int, num_points: int,
             seed: int, stride: int) -> gym.Env:
    """One training env: task env → Discrete(K) proposals → grounded observation → scene seeds → Monitor."""
    from stable_baselines3.common.monitor import Monitor

    from policies.rl.env import make_proposal_env

    env = make_proposal_env(task, split=split, proposer=proposer, num_proposals=num_proposals, num_points=num_points,
                            grounded=True, on_masked="error", num_objects=num_objects)
    return Monitor(SceneSeeds(env, seed, stride))


class SceneSeeds(gym.Wrapper):
    """Reset ``e`` (0, 1, …) uses scene seed ``seed + e · stride``, whatever seed the caller passes
    (SB3 passes none after the first reset); ``info["scene_seed"]`` names it."""

    def __init__(self, env: gym.Env, seed: int, stride: int = 1):
        super().__init__(env)
        self.seed, self.stride, self.episode = int(seed), int(stride), 0

    def reset(self, *, seed=None, options=None):
        s = self.seed + self.episode * self.stride
        self.episode += 1
        obs, info = self.env.reset(seed=s, options=options)
        return obs, {**info, "scene_seed": s}


def make_vec_env(args: argparse.Namespace, num_objects: int):
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from graspenvs.executor import default_start_method

    fns = [functools.partial(make_env, args.task, args.split, args.proposer, num_objects, args.num_proposals,
                             args.num_points, args.seed + i, args.n_envs) for i in range(args.n_envs)]
    return SubprocVecEnv(fns, start_method=default_start_method()) if args.n_envs > 1 else DummyVecEnv(fns)


# ---------------------------------------------------------------------------- 2. agent
def build_agent(args: argparse.Namespace, venv) -> Any:
    from sb3_contrib import MaskablePPO

    from policies.rl.network import ProposalSetPolicy, load_alignment_weights

    model = MaskablePPO(ProposalSetPolicy, venv, n_steps=args.n_steps, batch_size=args.batch_size,
                        n_epochs=args.n_epochs, learning_rate=args.lr, gamma=args.gamma, gae_lambda=args.gae_lambda,
                        clip_range=args.clip_range, ent_coef=args.ent_coef, vf_coef=args.vf_coef,
                        max_grad_norm=args.max_grad_norm, seed=args.seed, device="cpu", verbose=0)
    if args.init == "bc":
        load_alignment_weights(model.policy, args.bc_checkpoint)
    else:  # a near-uniform first policy, as SB3 does with gain 0.01 on its action layer
        last = model.policy.actor_net.out[-1]
        with torch.no_grad():
            last.weight.mul_(0.01)
            last.bias.zero_()
    return model


CURVE_FIELDS = ["episode", "env_steps", "worker", "success", "attempts"]


def write_curve(path: Path, rows: list[dict]) -> None:
    """``learning_curve.csv``: one row per finished training episode (rewritten whole, then renamed,
    so a killed run leaves the last complete file)."""
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, CURVE_FIELDS)
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)


def progress_line(rows: list[dict], window: int, elapsed_s: float) -> str:
    """One line on the last ``window`` training episodes: success rate and attempts per success."""
    last = rows[-window:]
    ok = [r["attempts"] for r in last if r["success"]]
    steps = f"{np.mean(ok):.2f}" if ok else "-"
    return (f"[train] {elapsed_s / 60:5.1f} min  env steps {rows[-1]['env_steps']:6d}  episodes {len(rows):5d}  "
            f"last {len(last)}: success {np.mean([r['success'] for r in last]):.1%}, planning steps {steps}")


def callbacks(rows: list[dict], warmup: int, budget_s: float | None, curve: Path | None = None, window: int = 50):
    """Episode logger (one row per finished training episode, stops at the time budget; every
    ``window`` episodes a progress line on stdout and ``curve`` rewritten) + the critic warm-up switch."""
    from stable_baselines3.common.callbacks import BaseCallback

    class EpisodeLog(BaseCallback):
        def _on_training_start(self) -> None:
            self.t0 = time.perf_counter()

        def _on_step(self) -> bool:
            for i, info in enumerate(self.locals["infos"]):
                ep = info.get("episode")
                if ep is not None:
                    rows.append({"episode": len(rows), "env_steps": self.num_timesteps, "worker": i,
                                 "success": int(ep["r"] > 0), "attempts": int(ep["l"])})
                    if len(rows) % window == 0:
                        print(progress_line(rows, window, time.perf_counter() - self.t0), flush=True)
                        if curve is not None:
                            write_curve(curve, rows)
            return budget_s is None or time.perf_counter() - self.t0 < budget_s

    class CriticWarmup(BaseCallback):
        def _on_training_start(self) -> None:
            self.rollouts = 0
            self.model.policy.actor_frozen = warmup > 0

        def _on_rollout_end(self) -> None:  # called before the update on this rollout
            self.rollouts += 1
            self.model.policy.actor_frozen = self.rollouts <= warmup

        def _on_step(self) -> bool:
            return True

    return [EpisodeLog(), CriticWarmup()]


# ---------------------------------------------------------------------------- 3. held-out evaluation
def evaluate(args: argparse.Namespace, policy: str, out: Path, checkpoint: Path | None = None) -> dict[str, Any]:
    """``policy`` on the held-out fresh scenes with the evaluation engine (resumes ``out``); its metrics."""
    from eval.config import EvalConfig
    from eval.run import run_eval

    s = run_eval(EvalConfig(out=str(out), task=args.task, split=args.split, policy=policy, proposer=args.proposer,
                            checkpoint=None if checkpoint is None else str(checkpoint), episodes=args.eval_episodes,
                            seed=args.eval_seed, num_objects=args.num_objects, workers=args.n_envs))
    return {k: s.get(k) for k in ("success_rate", "success_ci95", "episodes", "planning_steps_success",
                                  "planning_steps_all", "grasp_success_rate")}


def rolling(values: np.ndarray, window: int) -> np.ndarray:
    return np.array([values[max(0, i - window + 1): i + 1].mean() for i in range(len(values))])


def plot(rows: list[dict], evaluation: dict[str, dict], args: argparse.Namespace, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.array([r["env_steps"] for r in rows])
    succ = np.array([r["success"] for r in rows], float)
    att = np.array([r["attempts"] for r in rows], float)
    att_ok = np.where(succ > 0, att, np.nan)
    roll_steps = np.array([np.nanmean(att_ok[max(0, i - args.window + 1): i + 1])
                           if np.isfinite(att_ok[max(0, i - args.window + 1): i + 1]).any() else np.nan
                           for i in range(len(rows))])
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.0), dpi=110)
    colours = {"random": "tab:gray", "top_score": "tab:orange", "oracle": "tab:green", "a2": "tab:purple",
               "ppo": "tab:blue"}
    for ax, y, key, label in ((axes[0], rolling(succ, args.window), "success_rate", "episode success rate"),
                              (axes[1], roll_steps, "planning_steps_success", "planning steps (successful episodes)")):
        ax.plot(steps, y, color="tab:blue", label=f"PPO training episodes (rolling {args.window})")
        for name, ev in evaluation.items():
            if ev.get(key) is not None:
                ax.axhline(ev[key], color=colours.get(name, "k"), ls="--" if name != "ppo" else ":",
                           label=f"{name if name != 'ppo' else 'PPO greedy, final'} held-out ({ev[key]:.2f})")
        ax.set(xlabel="environment steps (executed grasp attempts)", ylabel=label)
        ax.grid(alpha=0.3)
    axes[0].set_ylim(0, 1.05)
    axes[0].legend(fontsize=7, loc="lower right")
    fig.suptitle(f"MaskablePPO on {args.task} proposals ({args.proposer}, K={args.num_proposals}), init {args.init}; "
                 f"levels: {args.eval_episodes} held-out scenes")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.evaluate is not None:
        run = Path(args.evaluate)
        saved = json.loads((run / "hyperparameters.json").read_text())
        given = sys.argv[1:] if argv is None else argv
        held_out = {k: getattr(args, k) for k in HELD_OUT_FLAGS if "--" + k.replace("_", "-") in given}
        args = argparse.Namespace(**{**saved, **held_out, "evaluate": str(run),
                                     "run_held_out": (saved["eval_seed"], saved["eval_episodes"])})
        with open(run / "learning_curve.csv") as f:
            rows = [{k: int(v) for k, v in r.items()} for r in csv.DictReader(f)]
        meta = torch.load(run / "policy.pt", weights_only=True).get("meta", {})
        return finish(args, run, rows, float(meta.get("train_time_s", 0.0)), int(meta.get("env_steps", 0)))
    num_objects = args.num_objects or OBJECTS_PER_SCENE[(args.task, args.split)]
    warmup = args.critic_warmup if args.critic_warmup is not None else (2 if args.init == "bc" else 0)
    name = args.run_name or f"{args.task}_{args.init}_{dt.datetime.now(dt.UTC):%Y%m%dT%H%M%SZ}"
    run = Path(args.out) / name
    run.mkdir(parents=True, exist_ok=args.run_name is not None)
    hyper = {**vars(args), "num_objects": num_objects, "critic_warmup": warmup, "run": str(run)}
    (run / "hyperparameters.json").write_text(json.dumps(hyper, indent=2))

    venv = make_vec_env(args, num_objects)
    model = build_agent(args, venv)
    rows: list[dict] = []
    t0 = time.perf_counter()
    budget_s = None if args.time_budget_min is None else 60 * args.time_budget_min
    model.learn(total_timesteps=args.total_steps, progress_bar=True,
                callback=callbacks(rows, warmup, budget_s, run / "learning_curve.csv", args.window))
    train_s = time.perf_counter() - t0
    venv.close()
    model.save(run / "ppo_model.zip")
    from grasp_models.language.grounding import TEXT_FEATURES
    from policies.alignment.checkpoint import save_checkpoint

    net = model.policy.actor_net
    save_checkpoint(run / "policy.pt", net,
                    {"dim": net.dim, "heads": net.heads, "neighbours": net.neighbours, "num_points": args.num_points,
                     "text_features": TEXT_FEATURES},
                    {"trainer": "eval.train_rl (MaskablePPO)", "init": args.init, "env_steps": int(model.num_timesteps),
                     "episodes": len(rows), "train_time_s": round(train_s, 1), "run": name})
    write_curve(run / "learning_curve.csv", rows)
    return finish(args, run, rows, train_s, int(model.num_timesteps))


def finish(args: argparse.Namespace, run: Path, rows: list[dict], train_s: float, env_steps: int) -> dict[str, Any]:
    """Held-out evaluation of the run's policy and the baselines, ``evaluation.json`` and the plot
    (``evaluation_seed{S}_n{N}.json`` and no plot for a held-out set other than the run's own)."""
    evaluation: dict[str, dict] = {}
    own = getattr(args, "run_held_out", (args.eval_seed, args.eval_episodes)) == (args.eval_seed, args.eval_episodes)
    suffix = "" if own else f"_seed{args.eval_seed}_n{args.eval_episodes}"
    if args.eval_episodes > 0:
        shared = (Path(args.out) / "baselines" /
                  f"{args.task}_{args.split}_{args.proposer}_seed{args.eval_seed}_n{args.eval_episodes}")
        for b in args.baselines:
            evaluation[b] = evaluate(args, b, shared / b)
        evaluation["ppo"] = evaluate(args, "ppo", run / f"eval_ppo{suffix}", checkpoint=run / "policy.pt")
    succ = np.array([r["success"] for r in rows], float)
    summary = {"run": run.name, "env_steps": env_steps, "episodes": len(rows), "train_time_s": round(train_s, 1),
               "train_success_first_window": float(succ[: args.window].mean()) if len(succ) else None,
               "train_success_last_window": float(succ[-args.window:].mean()) if len(succ) else None,
               "held_out_seed": args.eval_seed, "held_out": evaluation}
    (run / f"evaluation{suffix}.json").write_text(json.dumps(summary, indent=2))
    if rows and own:
        plot(rows, evaluation, args, run / "learning_curve.png")
    print(json.dumps(summary, indent=2))
    print(f"wrote {run}/evaluation{suffix}.json" + ("" if own else f" and {run}/eval_ppo{suffix}/"))
    return summary


if __name__ == "__main__":
    main()
