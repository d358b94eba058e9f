"""Evaluation wall time with and without ``--record`` (rerun) and ``--video`` (target overhead ≤ 25 %).

The same benchmark episodes (seen pick cases, oracle policy, antipodal proposer, 128-px cameras as in
the CLI) run in four modes: plain, record, video, record + video. Physics is deterministic, so every
mode runs the very same attempts (checked). Each mode has its own env, built and warmed up with one
episode before timing (a video needs ``render_mode="rgb_array"``); a mode's time is the wall time of
its ``run_episode`` calls, observers' file writing included. Modes alternate episode by episode over
``--rounds`` rounds; the overhead is the median over rounds of the ratio to the plain mode's time in
the same round, which damps noise from other work on the machine (the times shown: fastest round).
CPU time (this process's threads + the ffmpeg encoder) is printed too: it does not depend on load.

Run: ``.venv/bin/python bench/bench_recording_overhead.py [--cases 3] [--rounds 5]``
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import gymnasium as gym

import graspenvs  # noqa: F401
from eval.observer import observer_from_config
from eval.rollout import EpisodeSpec, run_episode
from grasp_models.registry import make_proposer
from graspenvs.cases import load_cases
from policies import make_policy


class TimedObserver:
    """Passes the calls on and adds up the wall time spent in them (seconds)."""

    def __init__(self, inner):
        self.inner, self.seconds = inner, 0.0

    def _timed(self, fn, *a) -> None:
        t0 = time.perf_counter()
        fn(*a)
        self.seconds += time.perf_counter() - t0

    def on_reset(self, *a) -> None:
        self._timed(self.inner.on_reset, *a)

    def on_step(self, *a) -> None:
        self._timed(self.inner.on_step, *a)

    def on_end(self, *a) -> None:
        self._timed(self.inner.on_end, *a)


MODES = {"plain": (False, False), "record": (True, False), "video": (False, True), "record+video": (True, True)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cases", type=int, default=3, help="seen pick cases, one run each")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--camera-size", type=int, default=128)
    ap.add_argument("--video-size", type=int, default=320, help="video frame size (px), as graspenvs-eval --video-size")
    args = ap.parse_args()
    cases = load_cases("pick", "seen")[: args.cases]
    specs = [EpisodeSpec(key=f"{c.case_id}/run00", task="pick", split="seen", case_id=c.case_id, run=0, seed=1234,
                         scene=c.to_dict()) for c in cases]
    out = Path(tempfile.mkdtemp(prefix="bench_recording_"))
    envs, cfgs = {}, {}
    for mode, (record, video) in MODES.items():
        kwargs = {"camera_width": args.camera_size, "camera_height": args.camera_size}
        if video:  # as graspenvs-eval --video does
            kwargs["render_mode"] = "rgb_array"
            kwargs["human_render_camera_configs"] = {"width": args.video_size, "height": args.video_size}
        envs[mode] = gym.make("graspenvs/ClutterPick-v0", **kwargs)
        cfgs[mode] = {"record_dir": str(out / mode / "rec") if record else None,
                      "video_dir": str(out / mode / "vid") if video else None}
    proposer, policy = make_proposer("antipodal"), make_policy("oracle")

    def cpu_s() -> float:
        """CPU seconds of this process (all threads) and of its finished children (ffmpeg)."""
        t = os.times()
        return t.user + t.system + t.children_user + t.children_system

    inside = {m: 0.0 for m in MODES}  # wall time spent in the observers' calls, all rounds
    total = {m: 0.0 for m in MODES}  # wall time of the episodes, all rounds

    def run(mode: str, spec: EpisodeSpec, timed: bool = True) -> tuple[float, float, int]:
        env = envs[mode]
        inner = observer_from_config(cfgs[mode], env)
        observer = TimedObserver(inner) if inner is not None else None
        t0, c0 = time.perf_counter(), cpu_s()
        rec = run_episode(env, proposer, policy, spec, "oracle", "antipodal", observer=observer)
        wall_s = time.perf_counter() - t0
        if timed:
            total[mode] += wall_s
            inside[mode] += observer.seconds if observer is not None else 0.0
        return wall_s, cpu_s() - c0, rec["attempts"]

    for mode in MODES:  # warm-up: first render / first rerun stream / first ffmpeg start
        run(mode, specs[0], timed=False)
    wall = {m: [0.0] * args.rounds for m in MODES}
    cpu = {m: [0.0] * args.rounds for m in MODES}
    attempts_of: dict[str, list[int]] = {m: [] for m in MODES}
    for r in range(args.rounds):
        for i, spec in enumerate(specs):  # alternate modes episode by episode, rotating their order, so
            names = list(MODES)  # load changes and order effects hit every mode alike
            shift = (r * len(specs) + i) % len(names)
            for mode in names[shift:] + names[:shift]:
                w, c, n = run(mode, spec)
                wall[mode][r] += w
                cpu[mode][r] += c
                if r == 0:
                    attempts_of[mode].append(n)
    assert len({tuple(a) for a in attempts_of.values()}) == 1, f"modes ran different episodes: {attempts_of}"
    print(f"{len(specs)} episodes ({sum(attempts_of['plain'])} attempts), fastest of {args.rounds} rounds, "
          f"{args.camera_size}-px cameras, {args.video_size}-px video; load average now {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    print(f"  {'mode':<13} {'wall (s)':>9} {'CPU (s)':>9}  overhead: wall  CPU  (median over rounds of the "
          "paired ratio to plain; target ≤ 25 %)")
    for mode in MODES:
        w_over = 100 * (statistics.median(w / p for w, p in zip(wall[mode], wall["plain"])) - 1)
        c_over = 100 * (statistics.median(c / p for c, p in zip(cpu[mode], cpu["plain"])) - 1)
        print(f"  {mode:<13} {min(wall[mode]):9.2f} {min(cpu[mode]):9.2f}  {w_over:+13.1f}% {c_over:+5.1f}%")
    print("  time inside the observers' calls, relative to the rest of the same episodes (robust to load, "
          "but blind to background work: rerun's writer thread, the ffmpeg process):")
    for mode in list(MODES)[1:]:
        print(f"  {mode:<13} {inside[mode]:6.2f} s of {total[mode]:6.2f} s  ->  overhead "
              f"{100 * inside[mode] / (total[mode] - inside[mode]):+.1f}%")
    sizes = {m: sum(f.stat().st_size for f in (out / m).rglob("*") if f.is_file()) for m in MODES if m != "plain"}
    print("  files per episode: " + ", ".join(f"{m} {s / 1e6 / len(specs):.1f} MB"
                                               for m, s in sizes.items()) + f"  (in {out})")
    for env in envs.values():
        env.close()


if __name__ == "__main__":
    main()
