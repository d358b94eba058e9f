"""Observation cost with the sensor cameras' robot culled against the whole robot rendered, in one run.

For each task, two envs (``sensor_robot="full"`` and ``"culled"``, :mod:`graspenvs.sensor_visuals`) are
reset to the same benchmark cases of ``--split`` and their observations taken alternately
(``--repeats`` per case, at the reset state: the arm parked); prints the median and fastest time per
observation (the three 128-px camera captures and the point cloud), their ratio (target ≤ 0.4), how
many links the culling hid, and whether the valid points were identical in every pair.
Run: ``.venv/bin/python bench/bench_observation.py [--tasks pick pickplace place] [--cases 5]``
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np

import graspenvs  # noqa: F401
from graspenvs.cases import ENV_IDS, OBJECTS_PER_SCENE, SPLITS, TUNING_SPLIT, load_cases
from graspenvs.gym_env import current_observation
from graspenvs.threads import limit_blas_threads


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", nargs="+", choices=sorted(ENV_IDS), default=["pick", "pickplace"])
    ap.add_argument("--split", choices=SPLITS, default=TUNING_SPLIT)
    ap.add_argument("--cases", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    limit_blas_threads(1)
    for task in args.tasks:
        kw = {"split": args.split, "num_objects": OBJECTS_PER_SCENE[task, args.split]}
        envs = {m: gym.make(ENV_IDS[task], sensor_robot=m, **kw) for m in ("full", "culled")}
        times: dict[str, list[float]] = {m: [] for m in envs}
        hidden, identical = [], True
        for case in load_cases(task, args.split)[: args.cases]:
            obs = {m: e.reset(seed=0, options={"scene": case.to_dict()})[0] for m, e in envs.items()}
            identical &= all(np.array_equal(obs["full"][k][obs["full"]["valid"] > 0],
                                            obs["culled"][k][obs["culled"]["valid"] > 0])
                             for k in ("points", "rgb", "segmentation")) and \
                np.array_equal(obs["full"]["valid"], obs["culled"]["valid"])
            culling = envs["culled"].unwrapped._sensor_culling
            hidden.append(int((~culling.in_sight()).sum()))
            for _ in range(args.repeats):
                for m, e in envs.items():
                    t0 = time.perf_counter()
                    current_observation(e)
                    times[m].append(time.perf_counter() - t0)
        med = {m: statistics.median(v) for m, v in times.items()}
        print(f"{task} / {args.split}, {len(hidden)} cases × {args.repeats}: full median {1e3 * med['full']:.1f} ms "
              f"(fastest {1e3 * min(times['full']):.1f}), culled median {1e3 * med['culled']:.1f} ms (fastest "
              f"{1e3 * min(times['culled']):.1f}) → {med['culled'] / med['full']:.2f}× (target ≤ 0.4); links hidden "
              f"{min(hidden)}–{max(hidden)} of {len(culling.bodies)}; valid points identical: {identical}")
        for e in envs.values():
            e.close()


if __name__ == "__main__":
    main()
