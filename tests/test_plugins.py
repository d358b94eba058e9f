"""Plug-in proposers and policies: import paths and entry points, through the registries and the CLI."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from grasp_models.registry import make_proposer, proposer_names
from policies.registry import make_policy, policy_names

# A user's own module: a proposer that knows nothing about objects (object_ids stay -1) and also
# returns one grasp far outside the action box, and a policy that takes the last proposal.
PLUGIN = textwrap.dedent('''
    import numpy as np
    from graspenvs.grasp_set import GraspSet, frame_from_axes

    class CentroidGrasps:
        """A top-down grasp over the centroid of every object's points, scored by height."""

        def __init__(self, width=0.08):
            self.width = width

        def propose(self, points, segmentation=None, rng=None, colors=None):
            pos = []
            for o in np.unique(segmentation[segmentation >= 0]):
                p = points[(segmentation == o) & (points[:, 2] > 0.005)]
                if len(p):
                    c = p.mean(axis=0)
                    pos.append([c[0], c[1], max(p[:, 2].max() - 0.02, 0.012)])
            pos.append([10.0, 0.0, 0.1])  # outside the action box: dropped and counted
            pos = np.asarray(pos)
            rot = np.repeat(frame_from_axes(np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0]))[None],
                            len(pos), axis=0)
            return GraspSet.from_matrices(pos, rot, np.full(len(pos), self.width), pos[:, 2])

    def make(width=0.08):
        return CentroidGrasps(width)

    class LastProposal:
        name = "last"
        privileged = False

        def __init__(self, seed=None, checkpoint=None):
            self.checkpoint = checkpoint

        def reset(self, seed=None):
            pass

        def act(self, obs, proposals, info):
            return len(proposals) - 1

    NOT_CALLABLE = 3

    def wrong_type(**kwargs):
        return object()
''')


@pytest.fixture()
def plugin_dir(tmp_path, monkeypatch):
    (tmp_path / "my_grasps.py").write_text(PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    sys.modules.pop("my_grasps", None)
    yield tmp_path
    sys.modules.pop("my_grasps", None)


def test_import_path_plugins_build_and_bad_ones_say_why(plugin_dir):
    prop = make_proposer("my_grasps:make", width=0.05)
    assert type(prop).__name__ == "CentroidGrasps" and prop.width == 0.05
    pol = make_policy("my_grasps:LastProposal", seed=3, checkpoint="x.pt")
    assert pol.grasp is pol.place and pol.grasp.checkpoint == "x.pt" and pol.name == "last"
    with pytest.raises(ValueError, match="cannot import module 'no_such_module'"):
        make_proposer("no_such_module:make")
    with pytest.raises(ValueError, match="has no attribute 'missing'"):
        make_proposer("my_grasps:missing")
    with pytest.raises(TypeError, match="not callable"):
        make_proposer("my_grasps:NOT_CALLABLE")
    with pytest.raises(TypeError, match="no propose"):
        make_proposer("my_grasps:wrong_type")
    with pytest.raises(TypeError, match="lacks GraspPolicy"):
        make_policy("my_grasps:wrong_type")
    with pytest.raises(ValueError, match="unknown proposer 'nope'.*package.module:factory"):
        make_proposer("nope")


def test_entry_point_plugins_are_listed_and_built(plugin_dir):
    dist = plugin_dir / "my_grasps-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: my-grasps\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[graspenvs.proposers]\ncentroid = my_grasps:make\n\n"
                                           "[graspenvs.policies]\nlast = my_grasps:LastProposal\n")
    assert "centroid" in proposer_names() and "last" in policy_names()
    assert type(make_proposer("centroid")).__name__ == "CentroidGrasps"
    assert make_policy("last").name == "last"


def test_oracle_attributes_unlabelled_grasps_from_the_segmentation(plugin_dir, small_env):
    from graspenvs.proposals import propose_for_phase

    obs, info = small_env.reset(seed=3)
    counts: dict[str, int] = {}
    g = propose_for_phase(obs, info, make_proposer("my_grasps:make"), None, np.random.default_rng(0),
                          small_env.action_space, counts)
    assert counts["outside_action_space"] == 1 and counts["proposed"] == len(g) + 1
    assert np.all(g.object_ids == -1)
    oracle = make_policy("oracle")
    oracle.reset(seed=0)
    choice = oracle.act(obs, g, info)
    from grasp_models.grasp_ops import attribute_to_objects

    ids = attribute_to_objects(obs, g).object_ids
    assert ids[int(np.argmax(g.scores))] not in info["target_indices"]  # top_score would lift another object
    assert ids[choice] in info["target_indices"]


def test_plugin_proposer_runs_through_the_cli_with_two_workers(plugin_dir, tmp_path):
    out = tmp_path / "res"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(plugin_dir), os.environ.get("PYTHONPATH", "")]))
    cmd = [sys.executable, "-m", "eval.cli", "--task", "pick", "--split", "seen", "--policy", "oracle",
           "--proposer", "my_grasps:make", "--max-cases", "1", "--runs", "2", "--workers", "2",
           "--camera-size", "64", "--out", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False, env=env,
                          cwd=Path(__file__).resolve().parents[1])
    assert done.returncode == 0, done.stderr[-2000:]
    recs = [json.loads(x) for x in (out / "episodes.jsonl").read_text().splitlines()]
    assert sorted(r["key"] for r in recs) == ["pick_seen_00/run00", "pick_seen_00/run01"]
    for r in recs:
        assert r["proposer"] == "my_grasps:make" and r["outside_action_space"] == r["attempts"]
        assert all(a["outside_action_space"] == 1 and a["chosen_object"] >= 0 for a in r["attempt_log"])
    bad = subprocess.run(cmd[:-2] + ["--proposer", "my_grasps:missing", "--out", str(tmp_path / "bad")],
                         capture_output=True, text=True, timeout=300, check=False, env=env)
    assert bad.returncode != 0 and "has no attribute 'missing'" in bad.stderr
