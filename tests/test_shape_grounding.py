"""Zero-shot shape grounding of place references (grasp_models/language/shape_grounding.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from grasp_models.language import shape_classifier, shape_descriptor
from grasp_models.language import shape_grounding as sg
from grasp_models.language.grounding import colour_match


def _box(rng, centre, size, n=1500):
    """Points on the five visible faces of an axis-aligned box resting on the table (m)."""
    sx, sy, sz = size
    u = rng.uniform(-0.5, 0.5, (n, 3)) * size
    face = rng.integers(0, 5, n)
    u[face == 0, 2] = sz / 2
    u[face == 1, 0], u[face == 2, 0] = sx / 2, -sx / 2
    u[face == 3, 1], u[face == 4, 1] = sy / 2, -sy / 2
    return u + np.array([centre[0], centre[1], sz / 2])


def _ring(rng, centre, outer, inner, height, n=1500):
    """Top surface of an annulus (a roll of tape) resting on the table."""
    r = np.sqrt(rng.uniform(inner ** 2, outer ** 2, n))
    a = rng.uniform(0, 2 * np.pi, n)
    return np.stack([centre[0] + r * np.cos(a), centre[1] + r * np.sin(a), np.full(n, height)], 1)


def _pyramid(rng, centre, base, height, n=1500):
    """Surface of a square pyramid: the footprint narrows linearly to a point at the top."""
    z = height * (1 - np.sqrt(rng.uniform(0, 1, n)))
    half = 0.5 * base * (1 - z / height)
    xy = rng.uniform(-1, 1, (n, 2)) * half[:, None]
    return np.column_stack([centre[0] + xy[:, 0], centre[1] + xy[:, 1], z])


def test_descriptor_sees_holes_and_tapers_and_rejects_bad_input():
    rng = np.random.default_rng(0)
    names = shape_descriptor.DESCRIPTOR_NAMES
    box = dict(zip(names, shape_descriptor.shape_descriptor(_box(rng, (0, 0), np.array([0.05, 0.05, 0.05]))), strict=True))
    ring = dict(zip(names, shape_descriptor.shape_descriptor(_ring(rng, (0, 0), 0.036, 0.02, 0.024)), strict=True))
    pyr = dict(zip(names, shape_descriptor.shape_descriptor(_pyramid(rng, (0, 0), 0.05, 0.045)), strict=True))
    assert box["top_height"] == pytest.approx(0.05, abs=0.002) and box["length"] == pytest.approx(0.05, abs=0.004)
    assert ring["centre_share"] < 0.02 < box["centre_share"]          # the hole
    assert pyr["taper"] < 0.6 < box["taper"]                          # narrows towards the top
    with pytest.raises(ValueError, match="finite"):
        shape_descriptor.shape_descriptor(np.array([[0, 0, np.nan]] * 10))
    with pytest.raises(ValueError):
        shape_descriptor.shape_descriptor(np.zeros((3, 3)))


def test_colour_objects_split_apart_and_drop_specks():
    rng = np.random.default_rng(1)
    a, b = _box(rng, (0, 0), np.array([0.04] * 3)), _box(rng, (0.15, 0), np.array([0.04] * 3))
    speck = np.array([[0.3, 0.3, 0.01]])
    xyz = np.concatenate([a, b, speck])
    objects = sg.colour_objects(xyz, np.ones(len(xyz)))
    assert len(objects) == 2
    assert {tuple(sorted(set(np.digitize(o, [len(a), len(a) + len(b)])))) for o in objects} == {(0,), (1,)}
    assert sg.colour_objects(xyz, np.zeros(len(xyz))) == []


def test_classifier_fits_round_trips_and_names_a_corrupt_file(tmp_path):
    rng = np.random.default_rng(2)
    x = np.concatenate([rng.normal(0, 1, (40, len(shape_descriptor.DESCRIPTOR_NAMES))), rng.normal(3, 1, (40, len(shape_descriptor.DESCRIPTOR_NAMES)))])
    y = ["can"] * 40 + ["tape"] * 40
    clf = shape_classifier.train(x, y)
    assert (np.array(clf.categories)[clf.predict_proba(x).argmax(1)] == np.array(y)).mean() > 0.95
    clf.save(tmp_path / "c.json")
    again = shape_classifier.ShapeClassifier.load(tmp_path / "c.json")
    np.testing.assert_allclose(again.predict_proba(x), clf.predict_proba(x))
    (tmp_path / "bad.json").write_text('{"format": "graspenvs shape classifier v1", "descriptor": []}')
    with pytest.raises(ValueError, match="bad.json.*regenerate"):
        shape_classifier.ShapeClassifier.load(tmp_path / "bad.json")
    # a hidden layer whose arrays do not fit each other is refused, naming the file
    d = json.loads((tmp_path / "c.json").read_text())
    d["hidden"][0]["bias"] = d["hidden"][0]["bias"][:-1]
    (tmp_path / "cut.json").write_text(json.dumps(d))
    with pytest.raises(ValueError, match="cut.json.*regenerate"):
        shape_classifier.ShapeClassifier.load(tmp_path / "cut.json")
    # a v1 file (logistic regression, no hidden layer) still reads and predicts as one
    lr = shape_classifier.train(x, y, hidden=())
    d = json.loads((tmp_path / "c.json").read_text())
    d.update(format="graspenvs shape classifier v1", coefficients=lr.weight.tolist(), bias=lr.bias.tolist(),
             mean=lr.mean.tolist(), std=lr.std.tolist())
    del d["hidden"]
    (tmp_path / "v1.json").write_text(json.dumps(d))
    np.testing.assert_allclose(shape_classifier.ShapeClassifier.load(tmp_path / "v1.json").predict_proba(x),
                               lr.predict_proba(x))
    # the same data fits the same classifier
    np.testing.assert_array_equal(shape_classifier.train(x, y).predict_proba(x), clf.predict_proba(x))


def test_missing_classifier_file_says_reinstall_for_the_shipped_one_and_how_to_make_one_otherwise(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"none\.json not found.*python -m grasp_models\.language\.fit_shape_classifier"):
        shape_classifier.ShapeClassifier.load(tmp_path / "none.json")
    shipped_but_absent = shape_classifier.CHECKPOINT.with_name("shape_classifier_v0.json")  # same folder, no such file
    with pytest.raises(FileNotFoundError, match="reinstall graspenvs") as err:
        shape_classifier.ShapeClassifier.load(shipped_but_absent)
    assert "regenerate" not in str(err.value)


@pytest.fixture(scope="module")
def two_red_objects():
    """A rendered scene with two red seen objects: a cube (block) and a standing can, and a blue mug."""
    import gymnasium as gym

    import graspenvs  # noqa: F401
    from graspenvs.objects import load_catalogue
    from graspenvs.proposals import object_point_indices, sample_scene_points
    from graspenvs.scene import ClutterScene

    cat = load_catalogue()
    ids, xy = ["block_red", "can_red", "mug_blue"], [(0.0, -0.08), (0.0, 0.08), (0.1, 0.0)]
    poses = [[x, y, cat.get(i).size[2] / 2 + 1e-3, 1, 0, 0, 0] for i, (x, y) in zip(ids, xy, strict=True)]
    scene = ClutterScene(object_ids=ids, poses=poses, instruction="give me the red block", target_indices=[0])
    env = gym.make("graspenvs/ClutterPick-v0", num_objects=3)
    obs, _ = env.reset(seed=0, options={"scene": scene.to_dict()})
    env.close()
    points, mask = sample_scene_points(obs, 512, np.random.default_rng(0))
    keep = object_point_indices(obs)
    from scipy.spatial import cKDTree

    _, nearest = cKDTree(obs["points"][keep]).query(points[:, :3])
    return obs, points, mask, obs["segmentation"][keep][nearest]


def test_an_unknown_reference_keeps_the_colour_on_the_object_whose_shape_fits(two_red_objects):
    obs, points, mask, seg = two_red_objects
    # "cube" and "brick" are in neither split's vocabulary: no seen label, so the shape decides
    for text, fits, other in (("put it near the red cube", 0, 1), ("place this next to the red brick", 0, 1)):
        colour = colour_match(points[:, 3:], mask, text)
        assert colour[seg == 0, 1].mean() > 0.3 and colour[seg == 1, 1].mean() > 0.3   # both red (shaded sides less)
        out = sg.disambiguate_reference(text, obs, points, mask, colour)
        assert out[seg == fits, 1].mean() == pytest.approx(colour[seg == fits, 1].mean())   # kept
        assert out[seg == other, 1].mean() < 0.5 * colour[seg == other, 1].mean()            # lowered
    # a seen label is left to the network, unless seen labels are asked for too
    colour = colour_match(points[:, 3:], mask, "put it near the red block")
    out = sg.disambiguate_reference("put it near the red block", obs, points, mask, colour, seen_labels=True)
    assert out[seg == 0, 1].mean() == pytest.approx(colour[seg == 0, 1].mean())
    assert out[seg == 1, 1].mean() < 0.5 * colour[seg == 1, 1].mean()
    # a seen label, a pick clause, a text without colour: unchanged
    for text in ("put it near the red block", "give me the red cube", "put it near the cube"):
        colour = colour_match(points[:, 3:], mask, text)
        np.testing.assert_array_equal(sg.disambiguate_reference(text, obs, points, mask, colour), colour)


def test_the_policy_keeps_a_seen_labels_colour_on_the_named_shape_by_default(two_red_objects):
    from policies.alignment.policy import ground_clause

    obs, points, mask, seg = two_red_objects
    text = "put it near the red block"  # a seen label beside a red can
    plain = colour_match(points[:, 3:], mask, text)
    _, default = ground_clause(text, obs, points, mask)
    assert default[seg == 0, 1].mean() == pytest.approx(plain[seg == 0, 1].mean())   # the block keeps it
    assert default[seg == 1, 1].mean() < 0.5 * plain[seg == 1, 1].mean()            # the can loses it
    for mode in ("unseen", "off"):
        np.testing.assert_array_equal(ground_clause(text, obs, points, mask, mode)[1], plain)
    with pytest.raises(ValueError, match="shape_grounding: expected"):
        ground_clause(text, obs, points, mask, "yes")


def test_a_reference_that_is_all_colour_name_is_scored_by_its_noun():
    # "lemon", "banana", "green apple" are names of the XKCD colour table: the colour match takes the
    # whole phrase, and the shape score must still compare the objects with the fruit, not with nothing
    assert [sg.shape_name(r) for r in ("lemon", "green apple", "teal cross block", "red mug")] == \
        ["lemon", "apple", "cross block", "mug"]
    d = len(shape_descriptor.DESCRIPTOR_NAMES)
    clf = shape_classifier.ShapeClassifier(("apple", "block", "bottle"), np.zeros(d), np.ones(d),
                                           np.eye(d, 3) * 10.0, np.zeros(3))
    apple_like, block_like = np.eye(d)[0], np.eye(d)[1]
    for reference in ("green apple", "apple"):
        scores = sg.shape_scores(reference, np.stack([apple_like, block_like]), clf)
        assert scores[0] > scores[1] + 0.3, reference
