"""Benchmark cases: committed settled scenes (``pick_seen.json`` ...), and the command that makes them.

A case file is ``{"version": 1, "task": ..., "split": ..., "generator": {...}, "cases": [ClutterScene...]}``.
Cases store **settled** poses, so loading one never re-drops objects (A² re-drops, which makes its
clutter depend on the physics engine and machine speed).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

from graspenvs.novel_words import NOVEL_SPLIT
from graspenvs.scene import ClutterScene

CASES_DIR = Path(__file__).resolve().parent
# The splits with case files: seen and unseen are A²'s benchmark splits, for reporting only; val is
# where defaults are chosen and tuned (seen objects and words plus stand-ins for novel objects no
# model trained on, graspenvs.objects.validation; docs/protocol.md, "Splits").
# val-novel: the val place and pick-n-place scenes with their place clauses in words of neither
# split (graspenvs.novel_words), where a change's effect on new words is measured before the unseen
# split reports it.
SPLITS = ("seen", "unseen", "val", "val-novel")
REPORT_SPLITS = ("seen", "unseen")
TUNING_SPLIT = "val"
# A² sizes: pick 10 seen / 5 unseen cases (15 objects; unseen 10), place 20 / 10 (8 objects + the
# held one), pick-n-place 8 / 4 (15 in the grasp zone + 8 in the place zone; unseen 10 + 8, since the
# unseen split has 18 objects). Val: as seen, with 10 pick-n-place cases.
CASE_COUNTS = {("pick", "seen"): 10, ("pick", "unseen"): 5, ("pick", "val"): 10,
               ("place", "seen"): 20, ("place", "unseen"): 10, ("place", "val"): 20,
               ("pickplace", "seen"): 8, ("pickplace", "unseen"): 4, ("pickplace", "val"): 10,
               ("place", NOVEL_SPLIT): 20, ("pickplace", NOVEL_SPLIT): 10}
OBJECTS_PER_SCENE = {("pick", "seen"): 15, ("pick", "unseen"): 10, ("pick", "val"): 15,
                     ("place", "seen"): 8, ("place", "unseen"): 8, ("place", "val"): 8,
                     ("pickplace", "seen"): 15, ("pickplace", "unseen"): 10, ("pickplace", "val"): 15,
                     ("place", NOVEL_SPLIT): 8, ("pickplace", NOVEL_SPLIT): 15}
CASE_SEED_BASE = {("pick", "seen"): 100_000, ("pick", "unseen"): 200_000, ("place", "seen"): 300_000,
                  ("place", "unseen"): 400_000, ("pickplace", "seen"): 500_000, ("pickplace", "unseen"): 600_000,
                  ("pick", "val"): 700_000, ("place", "val"): 800_000, ("pickplace", "val"): 900_000,
                  ("place", NOVEL_SPLIT): 800_000, ("pickplace", NOVEL_SPLIT): 900_000}  # val's scenes
# object sets benchmark cases can be made of ("randomised" is training data, never a benchmark)
CASE_OBJECT_SETS = ("procedural", "ycb")
ENV_IDS = {"pick": "graspenvs/ClutterPick-v0", "place": "graspenvs/ClutterPlace-v0",
           "pickplace": "graspenvs/ClutterPickPlace-v0"}


def case_file(task: str, split: str, folder: str | os.PathLike[str] | None = None) -> Path:
    """``folder/<task>_<split>.json`` (default folder: the shipped cases, :data:`CASES_DIR`)."""
    return Path(CASES_DIR if folder is None else folder) / f"{task}_{split}.json"


def load_cases(task: str, split: str, folder: str | os.PathLike[str] | None = None) -> list[ClutterScene]:
    """The cases of ``task`` / ``split``: the shipped ones, or those ``make-cases --out folder`` wrote
    (ValueError for an unknown pair or a corrupt file, FileNotFoundError for a missing one)."""
    if (task, split) not in CASE_COUNTS:
        raise ValueError(f"no benchmark cases for task={task!r} split={split!r}; known: {sorted(CASE_COUNTS)}")
    path = case_file(task, split, folder)
    remake = f"graspenvs-eval make-cases --task {task} --split {split} --out {path.parent}"
    if not path.exists():
        if folder is None:
            raise FileNotFoundError(f"{path} is missing: it ships with graspenvs, so this installation is "
                                    "incomplete; reinstall graspenvs (from a clone: `pip install .`)")
        raise FileNotFoundError(f"{path} is missing; make it with `{remake}`")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        return [ClutterScene.from_dict(c) for c in data["cases"]]
    except (UnicodeDecodeError, ValueError, KeyError, TypeError) as exc:
        fix = (f"restore it with `git checkout -- {path.name}` in its folder or reinstall graspenvs"
               if folder is None else f"make it again with `{remake}`")
        raise ValueError(f"case file {path} is corrupt ({type(exc).__name__}: {exc}); {fix}") from exc


def make_cases(task: str, split: str, object_set: str = "procedural") -> list[ClutterScene]:
    """Generate the cases by dropping fresh piles from fixed seeds (deterministic); val-novel's are the
    shipped val cases reworded (:func:`novel_place_case`, no simulation)."""
    import gymnasium as gym
    from tqdm import tqdm

    import graspenvs  # noqa: F401

    if split == NOVEL_SPLIT:
        from graspenvs.objects import load_catalogue

        catalogue = load_catalogue(object_set)
        return [novel_place_case(c, catalogue) for c in load_cases(task, TUNING_SPLIT)]

    env = gym.make(ENV_IDS[task], split=split, num_objects=OBJECTS_PER_SCENE[(task, split)], object_set=object_set)
    cases = []
    for i in tqdm(range(CASE_COUNTS[(task, split)]), desc=f"cases {task}/{split}"):
        env.reset(seed=CASE_SEED_BASE[(task, split)] + i)
        cases.append(env.unwrapped.current_scene(case_id=f"{task}_{split}_{i:02d}"))
    env.close()
    return cases


def novel_place_case(case: ClutterScene, catalogue) -> ClutterScene:
    """The val case ``case`` (a :class:`~graspenvs.scene.ClutterScene` with a place clause) in the
    validation vocabulary: the same scene, objects, targets and relation region; the relation word
    drawn from val-novel's words of that region (rng seeded by the case's seed), the reference named by
    :func:`graspenvs.novel_words.novel_name`, and the reference indices re-derived as every candidate object of that name.

    Candidates are the objects the val case chose its reference among: the place zone's (pick-n-place:
    the objects after the ``grasp_zone_objects`` of the grasp zone) or every object but the held one
    (place task).
    """
    import numpy as np

    from graspenvs.language import PICKPLACE_JOINER, PLACE_TEMPLATES, join_pickplace_instruction
    from graspenvs.novel_words import novel_name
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


def add_make_cases_arguments(ap: argparse.ArgumentParser) -> None:
    """``graspenvs-eval make-cases`` (parser built by :mod:`eval.cli`)."""
    ap.description = ("Generate settled benchmark cases: fresh piles dropped from fixed seeds, stored with\n"
                      "their settled poses (deterministic), written to a new folder. Evaluate them with\n"
                      "`graspenvs-eval --cases DIR ...`. The shipped cases change only with --overwrite-shipped.")
    ap.add_argument("--task", choices=sorted({t for t, _ in CASE_COUNTS}), default="pick", help="the task the cases are for")
    ap.add_argument("--split", choices=SPLITS, nargs="+", default=list(REPORT_SPLITS), help="splits to generate")
    ap.add_argument("--object-set", choices=CASE_OBJECT_SETS, default="procedural",
                    help="procedural: the shipped objects; ycb: ManiSkill's YCB models (assets installed locally)")
    where = ap.add_mutually_exclusive_group()
    where.add_argument("--out", metavar="DIR", default=None,
                       help="folder for <task>_<split>.json (default: a new ./cases-<date>-<time>)")
    where.add_argument("--overwrite-shipped", action="store_true",
                       help=f"rewrite the shipped benchmark cases in {CASES_DIR} instead (procedural only)")


def make_cases_command(a: argparse.Namespace) -> int:
    """Write the cases a :func:`add_make_cases_arguments` namespace asks for; 2 on bad input (nothing written)."""
    splits = a.split
    problem = next((f"no cases for task {a.task!r} split {s!r}" for s in splits if (a.task, s) not in CASE_COUNTS), None)
    if a.overwrite_shipped:
        folder = CASES_DIR
        if a.object_set != "procedural":
            problem = "--overwrite-shipped rewrites the procedural benchmark; give --out DIR for other object sets"
    else:
        folder = Path(a.out) if a.out else Path(f"cases-{time.strftime('%Y%m%d-%H%M%S')}")
        if folder.resolve() == CASES_DIR:
            problem = f"{folder} holds the shipped cases: pass --overwrite-shipped to rewrite them"
        taken = [str(case_file(a.task, s, folder)) for s in splits if case_file(a.task, s, folder).exists()]
        problem = problem or (f"{', '.join(taken)} exists: choose another --out or remove it" if taken else None)
    if problem:
        print(f"graspenvs-eval make-cases: {problem}", file=sys.stderr)
        return 2
    folder.mkdir(parents=True, exist_ok=True)
    for split in splits:
        cases = make_cases(a.task, split, a.object_set)
        command = f"graspenvs-eval make-cases --task {a.task} --split {split}"
        if a.object_set != "procedural":
            command += f" --object-set {a.object_set}"
        doc = {"version": 1, "task": a.task, "split": split,
               "generator": {"command": command, "seed_base": CASE_SEED_BASE[(a.task, split)],
                             "objects_per_scene": OBJECTS_PER_SCENE[(a.task, split)]},
               "cases": [c.to_dict() for c in cases]}
        path = case_file(a.task, split, folder)
        path.write_text(json.dumps(doc, indent=1) + "\n")
        print(f"wrote {len(cases)} cases to {path}")
    return 0
