"""A² pick instructions: targets, determinism, template frequencies, the >3 rule."""

from __future__ import annotations

import dataclasses
from collections import Counter

import numpy as np
import pytest

from graspenvs.language import (
    PICK_TEMPLATES,
    Instruction,
    keyword_values,
    make_pick_instruction,
    matching_indices,
    render,
)
from graspenvs.objects import load_catalogue


@pytest.fixture(scope="module")
def cat():
    return load_catalogue()


@pytest.fixture(scope="module")
def scene(cat):
    ids = ["mug_red", "mug_blue", "cup_yellow", "can_red", "apple_red", "apple_green", "banana", "lemon",
           "marker_black", "block_red", "block_blue", "ball_yellow", "tape_brown", "screwdriver_red", "bowl_white"]
    return [cat.get(i) for i in ids]


def _matches(obj, inst: Instruction) -> bool:
    return inst.keyword in keyword_values(obj, inst.template)


def test_templates_table():
    assert set(PICK_TEMPLATES) == {"give_me_the", "i_need_a", "grasp_a", "i_want_a", "get_something"}
    assert sum(p for _, p in PICK_TEMPLATES.values()) == pytest.approx(1.0)
    assert PICK_TEMPLATES["give_me_the"] == ("give me the {keyword}", 0.4)
    assert render("give_me_the", "red mug") == "give me the red mug"
    assert render("grasp_a", "orange") == "grasp an orange object"
    assert render("get_something", "drink") == "get something to drink"
    assert render("i_need_a", "fruit") == "I need a fruit"


def test_targets_nonempty_and_match(cat, scene):
    rng = np.random.default_rng(0)
    for _ in range(500):
        inst = make_pick_instruction(rng, scene)
        assert inst.target_indices, inst
        assert list(inst.target_indices) == sorted(set(inst.target_indices))
        assert inst.keyword in inst.text
        for i in inst.target_indices:
            assert _matches(scene[i], inst), (inst, scene[i].id)
        everyone = matching_indices(scene, inst.template, inst.keyword)
        if len(everyone) <= 3:
            # every fitting object is acceptable, no non-fitting one is
            assert inst.target_indices == everyone
            assert all(not _matches(o, inst) for j, o in enumerate(scene) if j not in everyone)


def test_label_keywords_specific(scene):
    rng = np.random.default_rng(1)
    seen = 0
    while seen < 20:
        inst = make_pick_instruction(rng, scene)
        if inst.template == "give_me_the":
            seen += 1
            assert inst.text == f"give me the {inst.keyword}"
            assert all(scene[i].label == inst.keyword for i in inst.target_indices)


def test_deterministic(scene):
    a = [make_pick_instruction(np.random.default_rng(1234), scene) for _ in range(3)]
    assert a[0] == a[1] == a[2]
    r1, r2 = np.random.default_rng(7), np.random.default_rng(7)
    s1 = [make_pick_instruction(r1, scene) for _ in range(50)]
    s2 = [make_pick_instruction(r2, scene) for _ in range(50)]
    assert s1 == s2
    assert len({i.text for i in s1}) > 10  # and it does vary


def test_template_frequencies(scene):
    rng = np.random.default_rng(42)
    n = 2000
    counts = Counter(make_pick_instruction(rng, scene).template for _ in range(n))
    for name, (_, p) in PICK_TEMPLATES.items():
        assert counts[name] / n == pytest.approx(p, abs=0.04), (name, counts)


def test_more_than_three_matches_keeps_two(cat):
    # five red objects: "red" fits all five; three blue: all three kept
    ids = ["can_red", "mug_red", "apple_red", "block_red", "ball_red", "can_blue", "mug_blue", "ball_blue"]
    scene = [cat.get(i) for i in ids]
    red = matching_indices(scene, "grasp_a", "red")
    assert red == (0, 1, 2, 3, 4)
    rng = np.random.default_rng(0)
    kept_sets = set()
    blue_seen = False
    for _ in range(400):
        inst = make_pick_instruction(rng, scene)
        fits = matching_indices(scene, inst.template, inst.keyword)
        if len(fits) > 3:
            assert len(inst.target_indices) == 2
            assert set(inst.target_indices) <= set(fits)
            if inst.keyword == "red":
                kept_sets.add(inst.target_indices)
        else:
            assert inst.target_indices == fits
        if inst.keyword == "blue":
            blue_seen = True
            assert inst.target_indices == (5, 6, 7)
    assert blue_seen
    assert len(kept_sets) > 3  # the kept pair is sampled, not fixed


def test_duplicate_labels_are_all_targets(cat):
    scene = [cat.get("mug_red"), cat.get("banana"), cat.get("mug_red")]
    rng = np.random.default_rng(3)
    for _ in range(100):
        inst = make_pick_instruction(rng, scene)
        if inst.keyword == "red mug":
            assert inst.target_indices == (0, 2)


def test_missing_attributes_renormalise(cat):
    # a YCB-like object: no colours or functions, so only label / general / shape templates apply
    bare = dataclasses.replace(cat.get("apple_red"), colours=(), functions=(), shape="object")
    rng = np.random.default_rng(5)
    names = Counter(make_pick_instruction(rng, [bare]).template for _ in range(300))
    assert set(names) == {"give_me_the", "i_need_a"}
    assert names["give_me_the"] / 300 == pytest.approx(2 / 3, abs=0.08)


def test_errors(cat):
    with pytest.raises(ValueError, match="empty"):
        make_pick_instruction(np.random.default_rng(0), [])
    blank = dataclasses.replace(cat.get("lime"), label="", general="", colours=(), shape="", functions=())
    with pytest.raises(ValueError):
        make_pick_instruction(np.random.default_rng(0), [blank])
    with pytest.raises(ValueError, match="unknown template"):
        keyword_values(cat.get("lime"), "hand_me")


def test_unseen_scene_works(cat):
    scene = list(cat.split("unseen"))[:10]
    rng = np.random.default_rng(11)
    for _ in range(200):
        inst = make_pick_instruction(rng, scene)
        assert inst.target_indices and all(_matches(scene[i], inst) for i in inst.target_indices)


def test_pickplace_instruction_splits_into_its_clauses_by_phase():
    from graspenvs.language import instruction_for_phase, join_pickplace_instruction

    text = join_pickplace_instruction("get something to cut and chop", "place this near the white tape")
    assert text == "get something to cut and chop and place this near the white tape"
    assert instruction_for_phase(text, "grasp") == "get something to cut and chop"
    assert instruction_for_phase(text, "place") == "place this near the white tape"
    for plain in ("give me the red mug", "put it in the bowl"):  # not pick-n-place: whole text, any phase
        assert instruction_for_phase(plain, "grasp") == instruction_for_phase(plain, "place") == plain
