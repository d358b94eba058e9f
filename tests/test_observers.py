"""Recordings and videos of a real episode: what `--record` / `--video` write, read back with rerun / imageio."""

from __future__ import annotations

from collections import defaultdict

import gymnasium as gym
import imageio.v3 as iio
import numpy as np
import pytest
import rerun as rr
from PIL import Image

from eval.captions import artefact_path, describe_attempt
from eval.observer import ObserverGroup
from eval.recording import RerunObserver, gripper_wireframes
from eval.rollout import EpisodeSpec, run_episode
from eval.video import CAPTION_HEIGHT, EpisodeVideo, VideoObserver, caption_frame
from grasp_models.panda_hand import FINGER_ORIGIN_Z, PAD_Z_MAX
from grasp_models.registry import make_proposer
from graspenvs.grasp_set import frame_from_axes, matrix_to_quat_wxyz
from policies import make_policy

CAM = 64
SPEC = EpisodeSpec(key="random/seed3/ep0000", task="pick", split="seen", case_id="random_seen", run=0, seed=3)


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    """One oracle episode on a fresh 6-object scene, recorded and filmed."""
    out = tmp_path_factory.mktemp("observed")
    env = gym.make("graspenvs/ClutterPick-v0", num_objects=6, camera_width=CAM, camera_height=CAM,
                   render_mode="rgb_array")
    rec, vid = RerunObserver(out / "rec", env), VideoObserver(out / "vid", env)
    try:
        record = run_episode(env, make_proposer("antipodal"), make_policy("oracle"), SPEC, "oracle", "antipodal",
                             observer=ObserverGroup([rec, vid]))
    finally:
        env.close()
    return record, rec.last_path, vid.last_path


def _read_rrd(path) -> dict[str, list]:
    """entity path → list of (attempt or None for static, pyarrow record batch); clears are left out."""
    out: dict[str, list] = defaultdict(list)
    for chunk in rr.chunk.RrdReader(path).stream().to_chunks():
        rb = chunk.to_record_batch()
        if "Clear:is_recursive" in rb.schema.names:
            continue
        attempts = rb.column("attempt").to_pylist() if "attempt" in rb.schema.names else [None] * rb.num_rows
        for i, a in enumerate(attempts):
            out[chunk.entity_path].append((a, rb.slice(i, 1)))
    return out


def test_recording_holds_the_story_of_the_episode(episode):
    record, path, _ = episode
    assert path == artefact_path(path.parent, SPEC.key, ".rrd") and path.name == "random__seed3__ep0000.rrd"
    assert rr.chunk.RrdReader(path).blueprints(), "no default viewer layout in the file"
    data = _read_rrd(path)
    n = record["attempts"]
    assert n >= 1
    for entity in ["/world/cloud/rgb", "/world/cloud/segmentation", "/episode/instruction", "/episode/status",
                   "/episode/log", "/world/poses/proposed", "/world/poses/chosen"] + [
                   f"/world/cameras/cam{i}{sub}" for i in range(3) for sub in ("", "/rgb", "/depth")]:
        assert entity in data, f"{entity} missing from the recording"
    # the scene before every attempt and after the last one
    cloud_steps = sorted(a for a, _ in data["/world/cloud/rgb"])
    assert cloud_steps == list(range(1, n + 2))
    # every proposal of every attempt is drawn, one 7-point wireframe each, with its score
    proposed = {a: rb for a, rb in data["/world/poses/proposed"]}
    assert sorted(proposed) == list(range(1, n + 1))
    for a in record["attempt_log"]:
        rb = proposed[a["attempt"]]
        strips = rb.column("LineStrips3D:strips").to_pylist()[0]
        assert len(strips) == a["num_proposals"] and all(len(s) == 7 for s in strips)
        assert len(rb.column("score").to_pylist()[0]) == a["num_proposals"]
    chosen = [a for a, rb in data["/world/poses/chosen"] if "LineStrips3D:strips" in rb.schema.names]
    assert sorted(chosen) == list(range(1, n + 1))
    # the instruction, and one log line per attempt plus start and end, the last naming the result
    text = data["/episode/instruction"][0][1].column("TextDocument:text").to_pylist()[0][0]
    assert record["instruction"] in text
    log = sorted((a, rb.column("TextLog:text").to_pylist()[0][0]) for a, rb in data["/episode/log"])
    assert len(log) == n + 2
    assert log[-1][0] == n + 1 and record["termination"] in log[-1][1]
    # camera images have the camera's resolution; depth is in metres, positive where there is data
    rgb = data["/world/cameras/cam0/rgb"]
    assert sorted(a for a, _ in rgb) == list(range(1, n + 2))
    depth_rb = data["/world/cameras/cam0/depth"][0][1]
    fmt = depth_rb.column("DepthImage:format").to_pylist()[0][0]
    assert (fmt["width"], fmt["height"]) == (CAM, CAM)
    depth = np.frombuffer(bytes(depth_rb.column("DepthImage:buffer").to_pylist()[0][0]), dtype=np.float32)
    assert depth.size == CAM * CAM and 0.2 < depth[depth > 0].mean() < 1.5  # cameras sit ~0.7 m from the pile


def test_video_has_one_frame_per_primitive_plus_the_first(episode):
    record, _, path = episode
    assert path.suffix == ".mp4" and path.stem == "random__seed3__ep0000"
    frames = iio.imread(path)
    assert frames.shape == (record["attempts"] + 1, 512 + CAPTION_HEIGHT, 512, 3)
    for f in frames:
        assert f[:512].std() > 10  # a picture of the scene, not a blank buffer
        assert f[512:].max() > 128  # the caption text is there


def test_gripper_wireframe_matches_the_tcp_convention():
    """Top-down grasp closing along world y: fingertips at ±width/2 in y, below the palm, stem above it."""
    rot = frame_from_axes(np.array([0.0, 0.0, -1.0]), np.array([0.0, 1.0, 0.0]))
    pos = np.array([[0.1, -0.2, 0.05]])
    (w,) = gripper_wireframes(pos, matrix_to_quat_wxyz(rot)[None], np.array([0.06]))
    np.testing.assert_allclose(w[0], pos[0] + [0, 0.03, -PAD_Z_MAX], atol=1e-9)  # left fingertip, below TCP
    np.testing.assert_allclose(w[-1], pos[0] + [0, -0.03, -PAD_Z_MAX], atol=1e-9)
    np.testing.assert_allclose(w[2], pos[0] + [0, 0, -FINGER_ORIGIN_Z], atol=1e-9)  # palm centre, above TCP
    assert w[3, 2] > w[2, 2]  # the stem points back, away from the approach direction
    (open_hand,) = gripper_wireframes(pos, matrix_to_quat_wxyz(rot)[None], np.array([0.0]))
    assert np.isclose(abs(open_hand[0, 1] - open_hand[-1, 1]), 0.08)  # width 0 = fully open


def test_gif_fallback_and_frame_checks(tmp_path):
    frames = [np.full((32, 48, 3), v, dtype=np.uint8) for v in (30, 120, 220)]
    video = EpisodeVideo(tmp_path / "ep.mp4", fps=2, fmt="gif")
    for f in frames:
        video.add(caption_frame(f, ["title", "attempt 1: failed: empty"]))
    with pytest.raises(ValueError, match="differs from the first frame"):
        video.add(np.zeros((10, 10, 3), dtype=np.uint8))
    path = video.close()
    assert path == tmp_path / "ep.gif"
    with Image.open(path) as im:
        assert im.n_frames == 3 and im.size == (48, 32 + CAPTION_HEIGHT)
    assert EpisodeVideo(tmp_path / "none.mp4").close() is None  # no frame: no file
    with pytest.raises(ValueError, match="RGB frame"):
        caption_frame(np.zeros((4, 4)), ["x"])


def test_video_needs_an_rgb_array_env():
    env = gym.make("CartPole-v1")  # render_mode None
    with pytest.raises(ValueError, match="render_mode='rgb_array'"):
        VideoObserver("unused", env)


def test_artefact_names_are_safe_file_names(tmp_path):
    assert artefact_path(tmp_path, "pick_seen_03/run07", ".rrd").name == "pick_seen_03__run07.rrd"
    assert artefact_path(tmp_path, "a b/../c", ".mp4").name == "a_b__..__c.mp4"
    assert artefact_path(tmp_path, "..", ".mp4").name == "episode.mp4"


def test_attempt_descriptions():
    labels = ["red mug", "banana"]
    assert describe_attempt({"lifted_object": 0, "lifted_is_target": True}, labels) == (
        "success", "lifted 0: red mug (a target)")
    assert describe_attempt({"lifted_object": 1, "lifted_is_target": False}, labels)[0] == "partial"
    assert describe_attempt({"lifted_object": -1, "failure_reason": "slipped"}, labels) == ("failure", "failed: slipped")
    # a place step is judged by success / failure_reason, never by a grasp's lifted object
    assert describe_attempt({"phase": "place", "success": True, "lifted_object": -1}, labels)[0] == "success"
    assert describe_attempt({"phase": "place", "success": False, "failure_reason": "dropped",
                             "lifted_object": 0, "lifted_is_target": True}, labels) == ("failure", "place failed: dropped")


def test_pick_and_place_recording_has_one_step_per_primitive(tmp_path):
    """A pick-n-place episode: the place gets its own timeline step and is drawn as place spots."""
    from test_pickplace_env import two_zone_scene

    from grasp_models.registry import make_place_proposer

    env = gym.make("graspenvs/ClutterPickPlace-v0", num_objects=3, place_objects=2, camera_width=CAM,
                   camera_height=CAM, render_mode="rgb_array")
    spec = EpisodeSpec(key="pp/run00", task="pickplace", split="seen", case_id="pp", run=0, seed=0,
                       scene=two_zone_scene().to_dict())
    rec = RerunObserver(tmp_path / "rec", env)
    try:
        record = run_episode(env, make_proposer("antipodal"), make_policy("oracle"), spec, "oracle", "antipodal",
                             place_proposer=make_place_proposer(), observer=rec)
    finally:
        env.close()
    assert record["picked"], record  # a lone block: the oracle grasps it
    steps = len(record["attempt_log"])
    assert steps == record["attempts"] + 1  # the grasps, then the place
    data = _read_rrd(rec.last_path)
    chosen = sorted(a for a, _ in data["/world/poses/chosen"] if a is not None)
    assert chosen[-1] == steps  # the place has its own step after the last grasp
    place_batch = next(b for a, b in data["/world/poses/proposed"] if a == steps)
    names = " ".join(place_batch.schema.names)
    assert "Points3D" in names and "LineStrips3D" not in names  # place spots, not gripper wireframes
