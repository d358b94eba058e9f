"""RL throughput: PPO env steps per second with 1 and 2 simulator workers, and where the time goes.

Runs ``eval.train_rl``'s env and agent (MaskablePPO, the alignment-network actor-critic, pick,
antipodal proposals, K = 64) for ``--steps`` env steps per setting. With 1 worker (in-process) the
time is split into the task env (its ``step`` / ``reset``: physics and cameras), proposer (its ``propose`` calls),
observation grounding (colour match, seen-sentence projection, point sampling: the wrappers' own
time), PPO network in the rollouts (action selection) and PPO updates (between rollouts).
Run: ``.venv/bin/python bench/bench_rl_throughput.py [--steps 192]``
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict

import torch


def timed(obj, name: str, bucket: dict, key: str) -> None:
    """Wrap ``obj.name`` so its wall time adds to ``bucket[key]``."""
    fn = getattr(obj, name)

    def wrapper(*a, **kw):
        t0 = time.perf_counter()
        try:
            return fn(*a, **kw)
        finally:
            bucket[key] += time.perf_counter() - t0

    setattr(obj, name, wrapper)


def run(workers: int, steps: int, n_steps: int) -> tuple[float, dict]:
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv

    from eval.train_rl import build_agent, make_env, make_vec_env, parse_args

    args = parse_args(["--n-envs", str(workers), "--n-steps", str(n_steps), "--batch-size", "64", "--n-epochs", "4"])
    if args.gamma is None:  # revisions before the task's discount moved into parse_args (compare_revisions --base)
        from eval.train_rl import DEFAULT_GAMMA

        args.gamma = DEFAULT_GAMMA[args.task]
    bucket: dict[str, float] = defaultdict(float)
    if workers == 1:
        env = make_env(args.task, args.split, args.proposer, 15, args.num_proposals, args.num_points, args.seed, 1)
        wrapper = env.env.env.env            # Monitor → SceneSeeds → GroundedProposals → ProposalActionWrapper
        timed(wrapper.env, "step", bucket, "physics")
        timed(wrapper.env, "reset", bucket, "physics")
        timed(wrapper.proposer, "propose", bucket, "proposer")
        timed(env, "step", bucket, "env_total")
        timed(env, "reset", bucket, "env_total")
        venv = DummyVecEnv([lambda: env])
    else:
        venv = make_vec_env(args, 15)
    model = build_agent(args, venv)
    marks: dict[str, float] = {}

    class UpdateClock(BaseCallback):
        def _on_rollout_start(self) -> None:
            if "end" in marks:
                bucket["ppo_update"] += time.perf_counter() - marks.pop("end")

        def _on_rollout_end(self) -> None:
            marks["end"] = time.perf_counter()

        def _on_step(self) -> bool:
            return True

    model.learn(total_timesteps=n_steps * workers, callback=UpdateClock())   # warm-up: worker start, first reset
    bucket.clear()
    marks.clear()
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps, callback=UpdateClock(), reset_num_timesteps=False)
    wall = time.perf_counter() - t0
    if "end" in marks:
        bucket["ppo_update"] += time.perf_counter() - marks.pop("end")
    venv.close()
    return steps / wall, {"wall_s": wall, **bucket}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=192, help="env steps measured per setting (after a warm-up rollout)")
    ap.add_argument("--n-steps", type=int, default=64, help="PPO rollout length per worker")
    a = ap.parse_args()
    torch.set_num_threads(1)
    rates = {}
    for workers in (1, 2):
        rate, parts = run(workers, a.steps, a.n_steps)
        rates[workers] = rate
        line = f"{workers} worker(s): {rate:.2f} env steps/s ({a.steps} steps, {parts['wall_s']:.0f} s)"
        if workers == 1:
            wall = parts["wall_s"]
            env_total = parts["env_total"]
            shares = {"task env (physics, cameras)": parts["physics"], "proposer": parts["proposer"],
                      "observation (wrappers)": env_total - parts["physics"] - parts["proposer"],
                      "PPO updates": parts["ppo_update"],
                      "PPO action selection + SB3 loop": wall - env_total - parts["ppo_update"]}
            line += "; " + ", ".join(f"{k} {100 * v / wall:.0f} %" for k, v in shares.items())
        print(line, flush=True)
    print(f"2 workers / 1 worker: ×{rates[2] / rates[1]:.2f}")


if __name__ == "__main__":
    main()
