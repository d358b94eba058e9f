"""The committed benchmark cases: sizes, splits, and that their poses really are settled."""

from __future__ import annotations

import json

import numpy as np
import pytest

from graspenvs.cases import CASE_COUNTS, OBJECTS_PER_SCENE, case_file, load_cases
from graspenvs.objects import load_catalogue


@pytest.mark.parametrize("split", ["seen", "unseen"])
def test_case_files_have_protocol_sizes_and_split_objects(split):
    cases = load_cases("pick", split)
    assert len(cases) == CASE_COUNTS[("pick", split)]
    cat = load_catalogue()
    split_ids = set(cat.ids(split))
    for c in cases:
        assert set(c.object_ids) <= split_ids
        assert OBJECTS_PER_SCENE[("pick", split)] - 3 <= len(c.object_ids) <= OBJECTS_PER_SCENE[("pick", split)]
        assert c.target_indices and c.instruction and c.split == split
    assert len({c.case_id for c in cases}) == len(cases)
    assert json.loads(case_file("pick", split).read_text())["generator"]["command"].startswith("graspenvs-eval")


@pytest.mark.parametrize("task, split", [(t, s) for t in ("place", "pickplace") for s in ("seen", "unseen")])
def test_place_case_files_have_protocol_sizes_and_split_vocabulary(task, split):
    from graspenvs.relations import RELATIONS

    cases = load_cases(task, split)
    assert len(cases) == CASE_COUNTS[(task, split)]
    split_ids = set(load_catalogue().ids(split))
    for c in cases:
        assert set(c.object_ids) <= split_ids and c.split == split
        assert c.relation in RELATIONS[split] and c.reference_indices
        assert c.relation in c.instruction
        labels = {c.object_ids[i] for i in c.reference_indices}
        assert len({load_catalogue().get(i).label for i in labels}) == 1  # one reference label
        if task == "place":
            assert len(c.object_ids) == OBJECTS_PER_SCENE[(task, split)] + 1 and c.held_index == len(c.object_ids) - 1
            assert c.held_index not in c.reference_indices
        else:
            n_grasp = c.meta["grasp_zone_objects"]
            assert all(i < n_grasp for i in c.target_indices) and all(i >= n_grasp for i in c.reference_indices)


def test_unknown_case_set_is_a_clear_error():
    with pytest.raises(ValueError, match="no benchmark cases"):
        load_cases("stack", "seen")


def test_case_poses_are_settled(small_env):
    case = load_cases("pick", "seen")[0]
    small_env.reset(seed=0, options={"scene": case})
    now = np.array([o.pose.p[0].numpy() for o in small_env.unwrapped.objects])
    stored = np.asarray(case.poses)[:, :3]
    assert np.max(np.linalg.norm(now - stored, axis=1)) < 0.005  # metres
    assert small_env.unwrapped.instruction_text == case.instruction
