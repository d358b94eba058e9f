"""Same seed ⇒ same scene and same outcome, bit for bit, also in a fresh process."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np

SCRIPT = textwrap.dedent("""
    import json, sys, gymnasium as gym, graspenvs
    env = gym.make("graspenvs/ClutterPick-v0", num_objects=8, camera_width=48, camera_height=48)
    obs, info = env.reset(seed=int(sys.argv[1]))
    u = env.unwrapped
    print(json.dumps({"ids": info["object_ids"], "instruction": info["instruction"],
                      "targets": info["target_indices"],
                      "poses": [o.pose.raw_pose[0].tolist() for o in u.objects]}))
""")


def _scene_in_new_process(seed: int) -> dict:
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(seed)], capture_output=True, text=True,
                         timeout=300, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_same_seed_same_settled_poses_in_new_process():
    a = _scene_in_new_process(11)
    env = gym.make("graspenvs/ClutterPick-v0", num_objects=8, camera_width=48, camera_height=48)
    env.reset(seed=3)  # a different episode first: no state may leak into the next one
    _, info = env.reset(seed=11)
    poses = [o.pose.raw_pose[0].tolist() for o in env.unwrapped.objects]
    env.close()
    assert a["ids"] == info["object_ids"] and a["instruction"] == info["instruction"]
    assert a["targets"] == info["target_indices"]
    assert a["poses"] == poses  # exact float equality, not approximate
    b = _scene_in_new_process(12)
    assert b["poses"] != a["poses"]


def test_same_seed_same_outcome(small_env):
    from grasp_models.registry import make_proposer
    from policies import make_policy

    def episode():
        obs, info = small_env.reset(seed=21)
        proposer, policy = make_proposer("antipodal"), make_policy("top_score")
        policy.reset(seed=21)
        log = []
        for _ in range(3):
            v = obs["valid"] > 0
            g = proposer.propose(obs["points"][v], segmentation=obs["segmentation"][v],
                                 rng=np.random.default_rng(21))
            if len(g) == 0:
                break
            a = g.action(policy.act(obs, g, info))
            obs, _, term, trunc, info = small_env.step(a)
            log.append((a.tolist(), info["lifted_object"], info["failure_reason"],
                        [o.pose.raw_pose[0].tolist() for o in small_env.unwrapped.objects]))
            if term or trunc:
                break
        return log

    first, second = episode(), episode()
    assert first and first == second
