"""PPO on grasp proposals as action primitives (pick task), with a learning curve — read top to bottom.

Each PPO action picks one of K proposals of the analytic proposer (``Discrete(K)``,
:class:`graspenvs.proposal_wrapper.ProposalActionWrapper`); the env executes it as one grasp attempt
in physics; reward 1 when an acceptable target is lifted, else 0; ≤ 8 attempts per episode. SB3's
``MultiInputPolicy`` runs unchanged on the wrapper's ``Dict`` observation (flattened by its default
extractor). Episode ``e`` uses scene seed ``SEED + e``, so the random and oracle baselines below
run on **the same scenes** as the agent's first episodes.

Writes to ``--out``: ``learning_curve.csv`` (one row per training episode: env steps so far,
success, attempts, rolling success over ``--window`` episodes), ``baselines.csv`` (random and oracle
on the same scene seeds), ``learning_curve.png``, ``ppo_model.zip``.

Run (2-core CPU: ≈ 0.5 s per env step)::

    python -m policies.rl_ppo --steps 2000 --out results/ppo
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import graspenvs  # noqa: F401  (registers the env ids)
from graspenvs.proposal_wrapper import ProposalActionWrapper


class SceneSequence(gym.Wrapper):
    """Reset ``e`` (0, 1, …) uses seed ``seed + e`` whatever seed the caller passes (SB3 passes none)."""

    def __init__(self, env: gym.Env, seed: int):
        super().__init__(env)
        self.seed, self.episode = seed, 0

    def reset(self, *, seed=None, options=None):
        out = self.env.reset(seed=self.seed + self.episode, options=options)
        self.episode += 1
        return out


def make_env(seed: int, num_objects: int, num_proposals: int) -> gym.Env:
    from grasp_models.registry import make_proposer

    env = gym.make("graspenvs/ClutterPick-v0", split="seen", num_objects=num_objects)
    return SceneSequence(ProposalActionWrapper(env, make_proposer("antipodal"), num_proposals=num_proposals), seed)


def run_baseline(name: str, episodes: int, seed: int, num_objects: int, num_proposals: int) -> list[dict]:
    """``episodes`` episodes of a heuristic policy (policies.make_policy) on scene seeds seed, seed+1, …"""
    from policies import make_policy

    env = make_env(seed, num_objects, num_proposals)
    wrapper: ProposalActionWrapper = env.env
    policy, rows, steps = make_policy(name, seed=seed), [], 0
    for e in range(episodes):
        env.reset()
        policy.reset(seed + e)
        done, success, attempts = False, False, 0
        while not done:
            if len(wrapper.proposals) == 0:
                action = 0  # nothing proposed: any action ends the episode
            else:
                action = policy.act(wrapper.last_obs, wrapper.proposals, wrapper.last_info)
            _, reward, terminated, truncated, _ = env.step(action)
            steps, attempts, done = steps + 1, attempts + 1, terminated or truncated
            success = success or reward > 0
        rows.append({"policy": name, "episode": e, "env_steps": steps, "success": int(success), "attempts": attempts})
    env.close()
    return rows


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=2000, help="PPO environment steps (= grasp attempts)")
    ap.add_argument("--out", default="results/ppo")
    ap.add_argument("--seed", type=int, default=900000, help="scene seed of episode 0 (fresh scenes, not benchmark cases)")
    ap.add_argument("--num-objects", type=int, default=15)
    ap.add_argument("--num-proposals", type=int, default=64, help="K")
    ap.add_argument("--n-steps", type=int, default=128, help="PPO rollout length between updates")
    ap.add_argument("--window", type=int, default=20, help="episodes in the rolling success rate")
    ap.add_argument("--baseline-episodes", type=int, default=None,
                    help="episodes of random and oracle on the same scenes (default: as many as PPO ran)")
    args = ap.parse_args(argv)
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    # --- 1. the agent: PPO with SB3's default MultiInputPolicy on the Dict observation
    env = make_env(args.seed, args.num_objects, args.num_proposals)
    model = PPO("MultiInputPolicy", env, n_steps=args.n_steps, batch_size=min(64, args.n_steps), n_epochs=4,
                learning_rate=3e-4,
                gamma=0.95, ent_coef=0.01, seed=args.seed, verbose=0, device="cpu")

    # --- 2. a callback that logs every finished episode
    class EpisodeLogger(BaseCallback):
        def __init__(self):
            super().__init__()
            self.rows, self.success, self.attempts = [], False, 0

        def _on_step(self) -> bool:
            self.attempts += 1
            self.success = self.success or float(self.locals["rewards"][0]) > 0
            if self.locals["dones"][0]:
                self.rows.append({"policy": "ppo", "episode": len(self.rows), "env_steps": self.num_timesteps,
                                  "success": int(self.success), "attempts": self.attempts})
                self.success, self.attempts = False, 0
            return True

    logger = EpisodeLogger()
    t0 = time.perf_counter()
    model.learn(total_timesteps=args.steps, callback=logger, progress_bar=True)
    train_s = time.perf_counter() - t0
    model.save(out / "ppo_model.zip")
    env.close()

    # --- 3. random and oracle on the same scene seeds
    n_base = args.baseline_episodes or max(len(logger.rows), 1)
    baselines = [r for name in ("random", "oracle")
                 for r in run_baseline(name, n_base, args.seed, args.num_objects, args.num_proposals)]

    # --- 4. the learning curve: CSV + PNG
    rows = logger.rows
    succ = np.array([r["success"] for r in rows], dtype=float)
    for i, r in enumerate(rows):
        r["rolling_success"] = round(float(succ[max(0, i - args.window + 1): i + 1].mean()), 4)
    fields = ["policy", "episode", "env_steps", "success", "attempts", "rolling_success"]
    for name, table, cols in (("learning_curve.csv", rows, fields), ("baselines.csv", baselines, fields[:-1])):
        with open(out / name, "w", newline="") as f:
            w = csv.DictWriter(f, cols)
            w.writeheader()
            w.writerows(table)
    rate = {name: float(np.mean([r["success"] for r in baselines if r["policy"] == name])) for name in ("random", "oracle")}
    summary = {"ppo_env_steps": args.steps, "ppo_episodes": len(rows), "ppo_train_time_s": round(train_s, 1),
               "ppo_success_first_window": float(succ[: args.window].mean()) if len(succ) else None,
               "ppo_success_last_window": float(succ[-args.window:].mean()) if len(succ) else None,
               "baseline_episodes": n_base, "random_success": rate["random"], "oracle_success": rate["oracle"]}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    ax.plot([r["env_steps"] for r in rows], [r["rolling_success"] for r in rows], label=f"PPO (rolling {args.window} episodes)")
    ax.axhline(rate["random"], color="tab:gray", ls="--", label=f"random, same scenes ({rate['random']:.0%})")
    ax.axhline(rate["oracle"], color="tab:green", ls="--", label=f"oracle, same scenes ({rate['oracle']:.0%})")
    ax.set(xlabel="environment steps (grasp attempts)", ylabel="episode success rate", ylim=(0, 1.05),
           title=f"PPO on ClutterPick-v0 proposals (K={args.num_proposals}, {args.num_objects} objects)")
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "learning_curve.png")
    print(json.dumps(summary, indent=2))
    print(f"wrote {out / 'learning_curve.csv'}, {out / 'baselines.csv'}, {out / 'learning_curve.png'}")


if __name__ == "__main__":
    main()
