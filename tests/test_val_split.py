"""The validation split: seen objects and words plus stand-ins no model trained on, never an unseen one."""

from __future__ import annotations

import re

import numpy as np
import pytest

from graspenvs.cases import CASE_COUNTS, SPLITS, load_cases
from graspenvs.language import PICK_TEMPLATES, PLACE_TEMPLATES, split_keywords
from graspenvs.objects import load_catalogue, randomised_catalogue
from graspenvs.objects.validation import validation_objects
from graspenvs.relations import RELATIONS


def _words(texts) -> set[str]:
    return {w for t in texts for w in re.findall(r"[a-z]+", t.lower())}


@pytest.fixture(scope="module")
def catalogue():
    return load_catalogue()


def test_val_objects_are_the_seen_ones_and_fresh_stand_ins(catalogue):
    val = catalogue.split("val")
    seen, unseen = set(catalogue.ids("seen")), set(catalogue.ids("unseen"))
    stand_ins = [o for o in val if o.id not in seen]
    assert seen <= {o.id for o in val} and not unseen & {o.id for o in val}
    assert stand_ins and all(o.split == "val" for o in stand_ins)
    assert stand_ins == list(validation_objects())  # appended in order, deterministic
    # no model trained on them: none repeats a training shape of the randomised set
    training = {repr(sorted(o.geometry.items())) for o in randomised_catalogue()}
    assert not training & {repr(sorted(o.geometry.items())) for o in stand_ins}
    # and they are not unseen objects either: only the generic kinds of the training families, none of
    # the kinds that stand for the unseen objects (torus, star, pyramid, wedge)
    def kinds(objs):
        return {p.get("kind") for o in objs for p in [o.geometry, *o.geometry.get("parts", [])]}

    assert kinds(stand_ins) <= kinds(randomised_catalogue())
    assert not kinds(stand_ins) & {"torus", "star", "pyramid", "wedge"}


def test_val_words_are_seen_words(catalogue):
    seen_words = _words(w for kws in split_keywords(catalogue.split("seen")).values() for w in kws)
    val_words = _words(w for kws in split_keywords(catalogue.split("val")).values() for w in kws)
    unseen_only = _words(w for kws in split_keywords(catalogue.split("unseen")).values() for w in kws) - seen_words
    assert val_words <= seen_words and unseen_only and not val_words & unseen_only
    assert RELATIONS["val"] == RELATIONS["seen"]


@pytest.mark.parametrize("task", ["pick", "place", "pickplace"])
def test_val_cases_are_new_scenes_of_val_objects_and_seen_words(task, catalogue):
    cases = load_cases(task, "val")
    assert len(cases) == CASE_COUNTS[(task, "val")] and "val" in SPLITS
    pool = set(catalogue.ids("val"))
    seen_words = _words(w for kws in split_keywords(catalogue.split("seen")).values() for w in kws)
    seen_words |= _words(RELATIONS["seen"]) | _words(t for t, _ in PICK_TEMPLATES.values())
    seen_words |= _words(PLACE_TEMPLATES.values()) | {"and", "keyword", "relation", "reference", "an"}
    benchmark = {tuple(c.object_ids) for split in ("seen", "unseen") for c in load_cases(task, split)}
    for c in cases:
        assert c.split == "val" and set(c.object_ids) <= pool and tuple(c.object_ids) not in benchmark
        assert _words([c.instruction]) <= seen_words, c.instruction
    assert any(i.startswith("val_") for c in cases for i in c.object_ids)


def _split_words(catalogue, split: str) -> set[str]:
    words = _words(w for kws in split_keywords(catalogue.split(split)).values() for w in kws)
    return words | _words(o.category for o in catalogue.split(split)) | _words(RELATIONS[split])


def test_val_novel_words_are_in_neither_split(catalogue):
    from grasp_models.language.grounding import colour_table
    from graspenvs.novel_words import NOVEL_COLOURS, NOVEL_NOUNS, novel_name

    benchmark = _split_words(catalogue, "seen") | _split_words(catalogue, "unseen")
    novel = _words([*NOVEL_COLOURS.values(), *NOVEL_NOUNS.values(), *RELATIONS["val-novel"]])
    assert novel & benchmark == {"to"}  # "adjacent to", like the unseen split's "close to"
    assert set(NOVEL_COLOURS.values()) <= set(colour_table())  # the colour grounding can read them
    assert not set(NOVEL_NOUNS.values()) & set(colour_table())  # a noun is never taken for a colour
    # every seen and stand-in object has a name; relation regions mirror the benchmark's
    assert len({novel_name(o) for o in catalogue.split("val-novel")}) > 30
    assert {RELATIONS["val-novel"][w] for w in RELATIONS["val-novel"]} == set(RELATIONS["seen"].values())


@pytest.mark.parametrize("task", ["place", "pickplace"])
def test_val_novel_cases_are_the_val_scenes_in_new_words(task, catalogue):
    from graspenvs.cases import make_cases
    from graspenvs.novel_words import novel_name
    from graspenvs.relations import relation_region

    val, novel = load_cases(task, "val"), load_cases(task, "val-novel")
    assert len(novel) == CASE_COUNTS[(task, "val-novel")] == len(val)
    assert [c.to_dict() for c in make_cases(task, "val-novel")] == [c.to_dict() for c in novel]  # shipped = derived
    for v, n in zip(val, novel, strict=True):
        assert (n.object_ids, n.poses, n.target_indices, n.held_index) == (v.object_ids, v.poses, v.target_indices, v.held_index)
        assert n.relation in RELATIONS["val-novel"] and relation_region(n.relation) == relation_region(v.relation)
        objects = [catalogue.get(i) for i in n.object_ids]
        name = novel_name(objects[n.reference_indices[0]])
        assert n.instruction.endswith(f"{n.relation} the {name}"), n.instruction
        # the val references keep their names; any other candidate of the same name is valid too
        assert set(v.reference_indices) <= set(n.reference_indices)
        assert all(novel_name(objects[i]) == name for i in n.reference_indices)
        if task == "pickplace":
            assert n.instruction.startswith(n.meta["pick_instruction"] + " and ")


def test_val_novel_scenes_sample_new_words(catalogue):
    from graspenvs.language import make_place_instruction

    rng = np.random.default_rng(0)
    scene = list(catalogue.split("val-novel"))[:12]
    texts = [make_place_instruction(rng, scene, "val-novel").text for _ in range(20)]
    assert not _words(texts) & (_split_words(catalogue, "seen") - _words(PLACE_TEMPLATES.values()) - {"to"})
