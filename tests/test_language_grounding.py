"""Colour grounding, the seen-sentence projection, and no unseen word in training data or rules."""

import ast
import re
from pathlib import Path

import numpy as np
import pytest

from grasp_models.language import grounding
from grasp_models.language.grounding import (
    colour_match,
    colour_table,
    colour_words,
    instruction_colour,
    parse_place_clause,
    seen_projection,
    without_colour_words,
)
from graspenvs.language import PICK_TEMPLATES, PLACE_TEMPLATES, make_pick_instruction, make_place_instruction
from graspenvs.novel_words import NOVEL_COLOURS, NOVEL_NOUNS
from graspenvs.objects import load_catalogue
from graspenvs.relations import RELATIONS, relation_region

ROOT = Path(__file__).resolve().parents[1]
_WORD = re.compile(r"[a-z0-9_]+")  # "top_k" is one token, not "top"


def _words(texts) -> set[str]:
    return {w for t in texts for w in _WORD.findall(t.lower())}


def _vocabulary(split: str) -> set[str]:
    texts = [fmt for fmt, _ in PICK_TEMPLATES.values()] + list(PLACE_TEMPLATES.values())  # shared by both splits
    for o in load_catalogue():
        if o.split == split:
            texts += [o.label, o.general, o.shape, *o.colours, *o.functions]
    return _words([t.replace("{keyword}", "").replace("{relation}", "").replace("{reference}", "") for t in texts]
                  + list(RELATIONS[split]))


UNSEEN_ONLY = _vocabulary("unseen") - _vocabulary("seen")
# the validation vocabulary (graspenvs.novel_words): held out from training like the unseen words
NOVEL_ONLY = _words([*NOVEL_COLOURS.values(), *NOVEL_NOUNS.values(), *RELATIONS["val-novel"]]) - _vocabulary("seen")
HELD_OUT = UNSEEN_ONLY | NOVEL_ONLY


def test_unseen_only_vocabulary_is_what_the_split_is_about():
    # the words the unseen split tests: colours, shapes, functions, relations no training sentence has
    assert {"teal", "magenta", "cyan", "gold", "hexagonal", "decorate", "beside", "upside"} <= UNSEEN_ONLY
    assert not {"red", "block", "toy", "next", "to", "the"} & UNSEEN_ONLY
    assert {"sapphire", "tankard", "onto", "adjacent"} <= NOVEL_ONLY and not {"to", "the"} & NOVEL_ONLY


def test_no_unseen_or_validation_word_in_training_sentences_or_rules():
    # 1. every sentence the projection mixes (it is the training vocabulary of the network)
    assert not _words(seen_projection().sentences) & HELD_OUT
    # 2. what the behaviour-cloning data generator samples: seen objects, seen relations
    seen = [o for o in load_catalogue() if o.split == "seen"]
    rng = np.random.default_rng(0)
    texts = []
    for _ in range(300):
        scene = [seen[i] for i in rng.choice(len(seen), size=8, replace=False)]
        texts.append(make_pick_instruction(rng, scene).text)
        texts.append(make_place_instruction(rng, scene, "seen").text)
    assert not _words(texts) & HELD_OUT
    source = (ROOT / "policies/alignment/data.py").read_text()
    assert 'split="seen"' in source and '"unseen"' not in source and '"val-novel"' not in source
    # 3. hand-written rules: string constants in the grounding and policy code (docstrings excluded)
    # the shape classifier: fitted on seen-split objects only, to seen categories only
    source = (ROOT / "grasp_models/language/fit_shape_classifier.py").read_text()
    assert 'split="seen"' in source and '"unseen"' not in source and '"val-novel"' not in source
    from grasp_models.language.shape_classifier import shipped_classifier

    assert set(shipped_classifier().categories) <= {o.category for o in seen}
    for rel in ("grasp_models/language/grounding.py", "grasp_models/diffusion/dataset.py", "policies/alignment/policy.py", "policies/alignment/train.py",
                "policies/alignment/model.py", "grasp_models/language/shape_grounding.py",
                "grasp_models/language/fit_shape_classifier.py"):
        tree = ast.parse((ROOT / rel).read_text())
        docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                      if isinstance(n, ast.Module | ast.FunctionDef | ast.ClassDef) and n.body
                      and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
        constants = [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)
                     and id(n) not in docstrings]
        assert not _words(constants) & HELD_OUT, rel


def test_colour_words_come_from_the_xkcd_table():
    assert len(colour_table()) > 900
    assert colour_words("give me the teal cross block") == ["teal"]
    assert colour_words("I want a light blue object") == ["light blue"]     # longest match
    assert colour_words("get something to write") == []
    assert colour_words("a bored tanker") == []                             # whole words only ("red", "tan")
    assert instruction_colour("give me the red apple") == colour_table()["red"]  # first name only
    assert without_colour_words("give me the red apple") == "give me the apple"
    assert without_colour_words("put it near the blue mug") == "put it near the object"  # place: neutral reference
    assert instruction_colour("I need a toy") is None


def test_colour_match_picks_the_named_colour_out_of_rendered_points():
    # observed colours of a teal, a red and a blue object in our renders, and a padding row
    rgb = np.array([[0.23, 0.65, 0.65], [0.82, 0.32, 0.32], [0.30, 0.45, 0.70], [0.0, 0.0, 0.0]])
    mask = np.array([1, 1, 1, 0], np.float32)
    teal = colour_match(rgb, mask, "give me the teal cross block")
    red = colour_match(rgb, mask, "grasp a red object")
    assert teal.shape == (4, 2) and teal.dtype == np.float32
    assert teal[:, 1].argmax() == 0 and teal[0, 1] == pytest.approx(1.0) and teal[0, 0] > 0.5 > teal[1:, 0].max()
    assert red[:, 1].argmax() == 1 and red[1, 0] > 0.5 > red[[0, 2], 0].max()
    assert not teal[3].any() and not colour_match(rgb, mask, "I need a toy").any()


def test_projection_keeps_seen_sentences_and_moves_unseen_ones_to_their_meaning():
    p = seen_projection()
    for text in ("give me the red mug", "put it in the white bowl", "get something to drink"):
        assert p.nearest(text, 1)[0][0] == text
        assert float(p.project(text) @ p.project(text)) == pytest.approx(1.0, abs=1e-5)
    # unseen relation words land on seen relations of the same region (not "upside": MiniLM
    # does not put it near "on"/"in"; measured, and written in docs/results.md)
    for relation in ("on top of", "beside", "close to", "surrounding to"):
        w = p.relation_weights(relation)
        share = sum(x for r, x in zip(p.relations, w, strict=True)
                    if relation_region(r, "seen") == relation_region(relation, "unseen"))
        assert share > 0.5, (relation, share)
    assert parse_place_clause("move the object on top of the gold star") == ("move_the_object", "on top of", "gold star")
    assert parse_place_clause("give me the red mug") is None
    assert p.nearest("grasp a ring-shaped object", 1)[0][0] == "grasp a round object"
    # a coloured reference far from every seen label goes to the neutral reference (the colour match
    # finds it); a reworded seen label and a colourless unknown one keep the label path
    assert 0.6 < p.known_reference_similarity < 0.85
    assert p.nearest("move the object on top of the teal cross block", 1)[0][0] == "move the object on the object"
    assert p.nearest("put it next to the box of crackers", 1)[0][0] == "put it next to the cracker box"
    assert p.nearest("put it near the door wedge", 1)[0][0].endswith("the object") is False


def test_projection_settings_are_checked():
    with pytest.raises(ValueError):
        grounding.SeenProjection(top_k=0)
