"""A² instruction templates (pick and place) and the samplers that fill them from a scene's objects.

Place instructions ("put it {relation} the {reference}", three templates, uniform) are made by
:func:`make_place_instruction`; the relation vocabulary lives in :mod:`graspenvs.relations`.

Templates (A², sampled with p = .4 / .2 / .1 / .1 / .2; see docs/protocol.md):

==================  ==============================  ===================================
name                text                            keyword comes from
==================  ==============================  ===================================
``give_me_the``     "give me the {keyword}"         ``label``
``i_need_a``        "I need a {keyword}"            ``general``
``grasp_a``         "grasp a {keyword} object"      one of ``colours`` or the ``shape``
``i_want_a``        "I want a {keyword} object"     one of ``colours`` or the ``shape``
``get_something``   "get something to {keyword}"    one of ``functions``
==================  ==============================  ===================================

Acceptable targets are **every** scene object whose corresponding attribute contains the
keyword. Following A², when more than 3 objects fit, only 2 of them (sampled with the given rng)
are kept as the acceptable targets. The only departure from A²'s literal text: "a" becomes "an"
before a vowel ("grasp an orange object"); ``Instruction.template`` / ``keyword`` are unaffected.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

# name -> (format string with {keyword}, probability)
PICK_TEMPLATES: dict[str, tuple[str, float]] = {
    "give_me_the": ("give me the {keyword}", 0.4),
    "i_need_a": ("I need a {keyword}", 0.2),
    "grasp_a": ("grasp a {keyword} object", 0.1),
    "i_want_a": ("I want a {keyword} object", 0.1),
    "get_something": ("get something to {keyword}", 0.2),
}

# which object attribute(s) each template draws its keyword from
TEMPLATE_ATTRIBUTE: dict[str, str] = {
    "give_me_the": "label",
    "i_need_a": "general",
    "grasp_a": "colour/shape",
    "i_want_a": "colour/shape",
    "get_something": "function",
}

MAX_TARGETS_BEFORE_SUBSAMPLE = 3  # A²: when more than 3 objects fit ...
SUBSAMPLED_TARGETS = 2  # ... keep 2 of them


class _Describable(Protocol):
    label: str
    general: str
    colours: Sequence[str]
    shape: str
    functions: Sequence[str]


@dataclass(frozen=True)
class Instruction:
    """A pick instruction.

    Attributes:
        text: the sentence, e.g. ``"give me the red mug"``.
        template: key of :data:`PICK_TEMPLATES`.
        keyword: the word(s) filled into the template.
        target_indices: sorted indices into the scene's object list of the acceptable targets
            (never empty).
    """

    text: str
    template: str
    keyword: str
    target_indices: tuple[int, ...]


def keyword_values(obj: _Describable, template: str) -> tuple[str, ...]:
    """The keywords that object ``obj`` offers for ``template`` (empty if it offers none)."""
    attr = TEMPLATE_ATTRIBUTE.get(template)
    if attr is None:
        raise ValueError(f"unknown template {template!r}; known: {', '.join(PICK_TEMPLATES)}")
    if attr == "label":
        vals: tuple[str, ...] = (obj.label,)
    elif attr == "general":
        vals = (obj.general,)
    elif attr == "colour/shape":
        vals = tuple(obj.colours) + (obj.shape,)
    else:
        vals = tuple(obj.functions)
    # de-duplicate, keep order, drop empty / placeholder values
    out: list[str] = []
    for v in vals:
        if v and v not in ("object",) and v not in out:
            out.append(v)
    return tuple(out)


def matching_indices(scene_objects: Sequence[_Describable], template: str, keyword: str) -> tuple[int, ...]:
    """Indices of every scene object whose ``template`` attribute contains ``keyword`` (no subsampling)."""
    return tuple(i for i, o in enumerate(scene_objects) if keyword in keyword_values(o, template))


def _with_article(text: str) -> str:
    return re.sub(r"\ba ([aeiouAEIOU])", r"an \1", text)


def render(template: str, keyword: str) -> str:
    """The sentence of ``template`` filled with ``keyword`` ("a" → "an" before a vowel)."""
    fmt, _ = PICK_TEMPLATES[template]
    return _with_article(fmt.format(keyword=keyword))


def make_pick_instruction(rng: np.random.Generator, scene_objects: Sequence[_Describable]) -> Instruction:
    """Sample an A² pick instruction for a scene.

    Draws, in this order with ``rng``: the target object (uniform), the template (A²
    probabilities, renormalised over the templates the target has a keyword for), the keyword
    (uniform over the target's values), then, if more than 3 objects match, the 2 kept targets.
    The same rng state and scene always give the same instruction.

    Args:
        rng: numpy Generator (consumed).
        scene_objects: the scene's objects (e.g. :class:`graspenvs.objects.ObjectSpec`); indices
            in the result refer to this sequence.

    Raises:
        ValueError: empty scene, or an object offering no keyword for any template.
    """
    if len(scene_objects) == 0:
        raise ValueError("cannot make an instruction for an empty scene")
    target = int(rng.integers(len(scene_objects)))
    obj = scene_objects[target]
    names = [n for n in PICK_TEMPLATES if keyword_values(obj, n)]
    if not names:
        raise ValueError(f"object {getattr(obj, 'id', target)!r} has no label, general label, colour, shape "
                         "or function to describe it")
    p = np.array([PICK_TEMPLATES[n][1] for n in names], dtype=float)
    template = names[int(rng.choice(len(names), p=p / p.sum()))]
    options = keyword_values(obj, template)
    keyword = options[int(rng.integers(len(options)))]
    targets = matching_indices(scene_objects, template, keyword)  # contains `target`
    if len(targets) > MAX_TARGETS_BEFORE_SUBSAMPLE:
        kept = rng.choice(len(targets), size=SUBSAMPLED_TARGETS, replace=False)
        targets = tuple(sorted(targets[int(k)] for k in kept))
    return Instruction(text=render(template, keyword), template=template, keyword=keyword,
                       target_indices=tuple(int(t) for t in targets))


def split_keywords(objects: Sequence[_Describable]) -> dict[str, set[str]]:
    """Every keyword the objects offer, per template attribute (for seen/unseen vocabulary checks)."""
    out: dict[str, set[str]] = {a: set() for a in dict.fromkeys(TEMPLATE_ATTRIBUTE.values())}
    for o in objects:
        for name, attr in TEMPLATE_ATTRIBUTE.items():
            out[attr].update(keyword_values(o, name))
    return out


# ---------------------------------------------------------------- place instructions
# A²'s place templates (uniform); {relation} comes from graspenvs.relations.RELATIONS[split].
PLACE_TEMPLATES: dict[str, str] = {
    "put_it": "put it {relation} the {reference}",
    "place_this": "place this {relation} the {reference}",
    "move_the_object": "move the object {relation} the {reference}",
}


@dataclass(frozen=True)
class PlaceInstruction:
    """A place instruction.

    Attributes:
        text: e.g. ``"put it in the white bowl"``.
        template: key of :data:`PLACE_TEMPLATES`.
        relation: the relation word (``"in"``, ``"next to"`` ...).
        region: ``"in"`` or ``"out"`` (see :mod:`graspenvs.relations`).
        reference_label: the reference object's label (val-novel: its novel name).
        reference_indices: indices (into the candidate objects given) of **every** object with that label.
    """

    text: str
    template: str
    relation: str
    region: str
    reference_label: str
    reference_indices: tuple[int, ...]


def make_place_instruction(rng: np.random.Generator, scene_objects: Sequence[_Describable], split: str,
                           in_region_ok: Sequence[bool] | None = None) -> PlaceInstruction:
    """Sample an A² place instruction: region (in / out, equally likely), relation word of ``split``,
    reference object, template — drawn in this order with ``rng``.

    Args:
        scene_objects: candidate reference objects; indices in the result refer to this sequence.
        split: the relation vocabulary (``"seen"``, ``"unseen"``, ``"val"``; ``"val-novel"`` also names
            the reference in the validation vocabulary, :mod:`graspenvs.novel_words`).
        in_region_ok: per object, whether something can rest on/in it (a ball cannot carry anything);
            in-region relations only pick such objects. Default: all can.

    Raises:
        ValueError: empty scene or unknown split.
    """
    from graspenvs.relations import IN_REGION, OUT_REGION, RELATIONS

    if split not in RELATIONS:
        raise ValueError(f"unknown split {split!r}; expected one of {sorted(RELATIONS)}")
    if len(scene_objects) == 0:
        raise ValueError("cannot make a place instruction for an empty scene")
    ok = [True] * len(scene_objects) if in_region_ok is None else [bool(x) for x in in_region_ok]
    region = IN_REGION if rng.uniform() < 0.5 and any(ok) else OUT_REGION
    words = sorted(w for w, r in RELATIONS[split].items() if r == region)
    relation = words[int(rng.integers(len(words)))]
    pool = [i for i in range(len(scene_objects)) if ok[i] or region == OUT_REGION]
    ref = pool[int(rng.integers(len(pool)))]
    name = reference_name(split)
    label = name(scene_objects[ref])
    template = list(PLACE_TEMPLATES)[int(rng.integers(len(PLACE_TEMPLATES)))]
    text = PLACE_TEMPLATES[template].format(relation=relation, reference=label)
    refs = tuple(i for i, o in enumerate(scene_objects) if name(o) == label)
    return PlaceInstruction(text, template, relation, region, label, refs)


def reference_name(split: str) -> Callable[[Any], str]:
    """How a place clause of ``split`` names its reference: the object's label, or in the validation
    vocabulary (``"val-novel"``) :func:`graspenvs.novel_words.novel_name`."""
    from graspenvs.novel_words import NOVEL_SPLIT, novel_name

    return novel_name if split == NOVEL_SPLIT else (lambda o: o.label)


PICKPLACE_JOINER = " and "  # pick-n-place instruction = pick instruction + joiner + place instruction


def join_pickplace_instruction(pick_text: str, place_text: str) -> str:
    """The pick-n-place instruction: ``"grasp a round object and place this near the white tape"``."""
    return f"{pick_text}{PICKPLACE_JOINER}{place_text}"


def instruction_for_phase(text: str, phase: str) -> str:
    """The clause of ``text`` a decision in ``phase`` ("grasp" / "place") is about.

    A pick-n-place instruction (:func:`join_pickplace_instruction`) splits at the joiner that starts
    a place template ("... and put it / place this / move the object ..."): the grasp phase gets the
    pick clause, the place phase the place clause. Any other text is returned whole.
    """
    starts = [PICKPLACE_JOINER + t.split("{")[0] for t in PLACE_TEMPLATES.values()]
    cut = max(text.rfind(s) for s in starts)
    if cut <= 0:
        return text
    return text[:cut] if phase != "place" else text[cut + len(PICKPLACE_JOINER):]
