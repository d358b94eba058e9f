"""The validation vocabulary: place-clause words of **neither** benchmark split (split ``"val-novel"``).

The unseen split tests new relation words and new reference names at once, and it is a test set: no
choice may be made on it (docs/protocol.md, "Splits"). Val uses seen words only, so a change that
helps seen words and hurts new ones (a retrained place network, a grounding rule) looks good on val.
``val-novel`` closes that gap: the **same scenes** as the val cases, with the place clause reworded in
words no split, training sentence or rule of this repository has —

* relations (same regions as A²'s): in-region ``onto``, ``atop``; out-region ``alongside``, ``by``,
  ``adjacent to`` (:data:`graspenvs.relations.RELATIONS` ``["val-novel"]``);
* reference names: ``"{colour} {noun}"`` from the object's first colour word and its category, each
  replaced by a word of neither split (:data:`NOVEL_COLOURS`: XKCD colour-survey names, so the colour
  grounding can read them, as it reads the unseen split's "teal" or "gold"; :data:`NOVEL_NOUNS`:
  synonyms a person might use, none an XKCD colour name and none one of the shape grounding's probe
  nouns), e.g. "blue mug" → "sapphire tankard", "banana" (yellow) → "canary plantain".

Every object whose novel name equals the reference's is a valid reference (the protocol's rule, with
the novel names). The pick clause of a pick-n-place case keeps its val words. The words are fixed
here, by hand, before any figure was measured on them; ``tests/test_language_grounding.py`` checks
that none is a seen or unseen word, none is in a training sentence and none in the policy code.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Protocol

import numpy as np

NOVEL_SPLIT = "val-novel"
# seen colour word -> an XKCD colour name of neither split (CIE76 distance to the seen word's own XKCD
# colour: scarlet 22, sapphire 23, emerald 26, canary 21, ivory 26, chestnut 15, pumpkin 12,
# bubblegum 9, charcoal 23 — the spread of the unseen split's names around their objects' albedos)
NOVEL_COLOURS: dict[str, str] = {
    "red": "scarlet", "blue": "sapphire", "green": "emerald", "yellow": "canary", "white": "ivory",
    "brown": "chestnut", "orange": "pumpkin", "pink": "bubblegum", "black": "charcoal",
}
# seen (and stand-in) category -> a noun of neither split
NOVEL_NOUNS: dict[str, str] = {
    "apple": "pippin", "ball": "sphere", "banana": "plantain", "block": "slab", "bottle": "decanter",
    "bowl": "basin", "box": "package", "can": "canister", "cup": "beaker", "hammer": "gavel",
    "lemon": "citron", "lime": "citrus", "marker": "felt pen", "mug": "tankard", "orange": "mandarin",
    "peach": "nectarine", "pear": "quince", "screwdriver": "turnscrew", "tape": "adhesive roll",
    "toy": "trinket",
}


class _Named(Protocol):
    label: str
    category: str
    colours: Sequence[str]


def novel_name(obj: _Named) -> str:
    """The object's reference name in the validation vocabulary, e.g. ``"sapphire tankard"``.

    Raises:
        ValueError: the object's first colour or its category has no novel word (an unseen object:
            val-novel scenes hold seen objects and val stand-ins only).
    """
    colour = obj.colours[0] if obj.colours else None
    if colour not in NOVEL_COLOURS or obj.category not in NOVEL_NOUNS:
        raise ValueError(f"{obj.label!r} (colour {colour!r}, category {obj.category!r}) has no name in the "
                         "validation vocabulary; val-novel scenes hold seen objects and val stand-ins only")
    return f"{NOVEL_COLOURS[colour]} {NOVEL_NOUNS[obj.category]}"


def novel_place_case(case, catalogue):
    """The val case ``case`` (a :class:`~graspenvs.scene.ClutterScene` with a place clause) in the
    validation vocabulary: the same scene, objects, targets and relation region; the relation word
    drawn from val-novel's words of that region (rng seeded by the case's seed), the reference named by
    :func:`novel_name`, and the reference indices re-derived as every candidate object of that name.

    Candidates are the objects the val case chose its reference among: the place zone's (pick-n-place:
    the objects after the ``grasp_zone_objects`` of the grasp zone) or every object but the held one
    (place task).
    """
    from graspenvs.language import PICKPLACE_JOINER, PLACE_TEMPLATES, join_pickplace_instruction
    from graspenvs.relations import RELATIONS, relation_region

    if case.relation is None or not case.reference_indices:
        raise ValueError(f"case {case.case_id!r} has no place clause to reword")
    region = relation_region(case.relation)
    words = sorted(w for w, r in RELATIONS[NOVEL_SPLIT].items() if r == region)
    relation = words[int(np.random.default_rng(case.seed).integers(len(words)))]
    objects = [catalogue.get(i) for i in case.object_ids]
    name = novel_name(objects[case.reference_indices[0]])
    first = case.meta.get("grasp_zone_objects", 0) if case.held_index is None else 0
    candidates = [i for i in range(first, len(objects)) if i != case.held_index]
    refs = [i for i in candidates if novel_name(objects[i]) == name]
    place = PLACE_TEMPLATES[case.meta["place_template"]].format(relation=relation, reference=name)
    meta = {**case.meta, "place_instruction": place, "val_relation": case.relation,
            "val_instruction": case.instruction}
    if case.held_index is None:  # pick-n-place: "<pick clause> and <place clause>"
        pick = case.meta["pick_instruction"]
        if not case.instruction.startswith(pick + PICKPLACE_JOINER):
            raise ValueError(f"case {case.case_id!r}: instruction does not start with its pick clause")
        text = join_pickplace_instruction(pick, place)
    else:
        text = place
    return replace(case, instruction=text, relation=relation, reference_indices=refs, split=NOVEL_SPLIT,
                   case_id=case.case_id.replace("_val_", "_val-novel_"), meta=meta)
