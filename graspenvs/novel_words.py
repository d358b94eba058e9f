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
the novel names). :func:`graspenvs.cases.novel_place_case` rewords a val case; the pick clause of a
pick-n-place case keeps its val words. The words are fixed here, by hand, before any figure was
measured on them; ``tests/test_language_grounding.py`` checks that none is a seen or unseen word,
none is in a training sentence and none in the policy code.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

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
