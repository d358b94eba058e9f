"""Rerun recordings of episodes: what the cameras saw, what was proposed, what was chosen, what happened.

Open one with the rerun viewer (``rerun episode.rrd``; the viewer comes with ``rerun-sdk``). The
layout below is the contract the tests check. World frame, metres, z up; one timeline ``attempt``:
at ``attempt = k`` the recording shows the scene *before* attempt k, the poses proposed for it, the
chosen one and its outcome; at ``attempt = n + 1`` (after the last of n attempts) the final scene
and the episode result.

========================== =================================================================
entity path                what
========================== =================================================================
world/cloud/rgb            Points3D: the fused camera cloud (valid points) in its own colours
world/cloud/segmentation   Points3D: the same points coloured per scene object (class id =
                           object index + 1, 0 = table / robot; labels name the objects)
world/cameras/<name>       Transform3D + Pinhole (static): camera pose and intrinsics (OpenCV)
world/cameras/<name>/rgb   Image: that camera's RGB picture
world/cameras/<name>/depth DepthImage (m): depth of the valid points, 0 where there is none
world/poses/proposed       LineStrips3D: one gripper wireframe per proposed pose, coloured by
                           score (viridis: dark = low, yellow = high, within the set)
world/poses/chosen         LineStrips3D: the chosen pose, thick; green = success, orange =
                           partial (e.g. a non-target lifted), red = failure, white = unknown
episode/instruction        TextDocument (static): the instruction and episode key
episode/status             TextDocument: what happened at this attempt (markdown)
episode/log                TextLog: one line per attempt and one for the end
========================== =================================================================

:class:`EpisodeRecorder` is the Python API (usable on any env step); :class:`RerunObserver` plugs it
into :func:`eval.rollout.run_episode` (``graspenvs-eval --record DIR``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import gymnasium as gym
import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from matplotlib import colormaps

from eval.captions import Outcome, artefact_path, describe_attempt, object_labels
from grasp_models.panda_hand import FINGER_ORIGIN_Z, PAD_Z_MAX
from graspenvs.grasp_set import PANDA_MAX_WIDTH, quat_wxyz_to_matrix
from graspenvs.gym_env import CameraParams, camera_params

if TYPE_CHECKING:
    from typing_extensions import Self

__all__ = ["EpisodeRecorder", "Outcome", "PoseSet", "RerunObserver", "gripper_wireframes"]

APPLICATION_ID = "graspenvs"
STEM_LENGTH = 0.04  # m: the wireframe's stem, drawn from the palm backwards (against the approach)
CLOUD_RADIUS = 0.0015  # m, point radius in the 3D view
PROPOSED_RADIUS = 0.0006  # m, line radius of proposed poses
CHOSEN_RADIUS = 0.0025  # m, line radius of the chosen pose
PLACE_RADIUS = 0.004  # m, point radius of place candidates

OUTCOME_COLOURS: dict[str | None, tuple[int, int, int]] = {
    "success": (40, 200, 60), "partial": (255, 150, 0), "failure": (230, 30, 30), None: (255, 255, 255)}
BACKGROUND_COLOUR = (110, 110, 110)  # class 0: table, robot, nothing


class PoseSet(Protocol):
    """What a pose set needs for drawing: a :class:`~graspenvs.grasp_set.GraspSet` has all of it."""

    positions: np.ndarray  # (K, 3) TCP positions, world frame, m
    quats_wxyz: np.ndarray  # (K, 4) TCP orientations, wxyz
    scores: np.ndarray  # (K,) higher is better


def gripper_wireframes(positions: np.ndarray, quats_wxyz: np.ndarray, widths: np.ndarray | None = None) -> np.ndarray:
    """(K, 7, 3) world-frame polylines, one Panda-hand outline per TCP pose.

    TCP frame as in :mod:`graspenvs.grasp_set` (+z approach, +y closing): left fingertip → left finger
    base → palm centre → stem end → palm centre → right finger base → right fingertip. Fingers stand at
    y = ±width/2 and reach from the palm (z = -0.045 m) to the fingertips (z = +0.0095 m); a width of
    0 or None draws the hand fully open (0.08 m).
    """
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    k = len(positions)
    w = np.full(k, PANDA_MAX_WIDTH) if widths is None else np.asarray(widths, dtype=np.float64).reshape(k)
    half = np.where(w > 0, w, PANDA_MAX_WIDTH) / 2
    zt, zb, zs = PAD_Z_MAX, FINGER_ORIGIN_Z, FINGER_ORIGIN_Z - STEM_LENGTH
    local = np.zeros((k, 7, 3))
    local[:, :, 1] = np.stack([half, half, 0 * half, 0 * half, 0 * half, -half, -half], axis=1)
    local[:, :, 2] = [zt, zb, zb, zs, zb, zb, zt]
    if k == 0:
        return local
    rot = quat_wxyz_to_matrix(np.asarray(quats_wxyz, dtype=np.float64).reshape(k, 4))
    return np.einsum("kij,knj->kni", rot, local) + positions[:, None, :]


def _score_colours(scores: np.ndarray) -> np.ndarray:
    """(K, 3) uint8 viridis colours of scores normalised to the set's own range (all equal → top)."""
    s = np.asarray(scores, dtype=np.float64)
    if len(s) == 0:
        return np.zeros((0, 3), dtype=np.uint8)
    span = s.max() - s.min()
    t = (s - s.min()) / span if span > 0 else np.ones_like(s)
    return (colormaps["viridis"](t)[:, :3] * 255).astype(np.uint8)


def _object_palette(n: int) -> np.ndarray:
    """(n, 3) uint8 distinct colours for scene objects 0 … n-1 (tab20, repeating)."""
    return (colormaps["tab20"](np.arange(n) % 20)[:, :3] * 255).astype(np.uint8)


class EpisodeRecorder:
    """Writes one episode to an ``.rrd`` file (see the module docstring for the layout).

    Args:
        path: the ``.rrd`` file to write (parent folders are created; an existing file is replaced).
        name: recording name shown by the viewer, e.g. the episode key.
        cameras: the observation cameras (:func:`graspenvs.gym_env.camera_params`); with them,
            :meth:`log_observation` also logs each camera's RGB and depth image. Empty: cloud only.
        object_labels: a label per scene object index (shown for the segmentation colours).
        target_indices: scene objects the instruction asks for (marked "target" in the labels).

    Use as a context manager, or call :meth:`close` (it finalises the file).
    Example on any env step::

        rec = EpisodeRecorder("ep.rrd", name="my episode", cameras=camera_params(env))
        rec.log_instruction(obs["instruction"])
        rec.log_observation(1, obs)
        rec.log_poses(1, grasps, chosen=i)
        obs, reward, terminated, truncated, info = env.step(grasps.action(i))
        rec.log_attempt(1, "lifted the mug", outcome="success")
        rec.close()
    """

    def __init__(self, path: str | Path, *, name: str, cameras: Sequence[CameraParams] = (),
                 object_labels: Sequence[str] | None = None, target_indices: Sequence[int] = ()):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.cameras = list(cameras)
        self._stream = rr.RecordingStream(APPLICATION_ID, recording_id=f"{name}:{self.path.name}")
        self._stream.save(self.path, default_blueprint=self._blueprint())
        self._stream.send_recording_name(name)
        self._stream.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for cam in self.cameras:
            self._stream.log(
                f"world/cameras/{cam.name}",
                rr.Transform3D(translation=cam.cam2world[:3, 3], mat3x3=cam.cam2world[:3, :3]),
                rr.Pinhole(image_from_camera=cam.intrinsic, resolution=[cam.width, cam.height],
                           camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=0.1),
                static=True)
        self.set_objects(object_labels or [], target_indices)
        self._closed = False

    def _blueprint(self) -> rrb.Blueprint:
        cams = [rrb.Spatial2DView(origin=f"world/cameras/{c.name}", name=c.name,
                                  contents=[f"world/cameras/{c.name}/rgb"]) for c in self.cameras]
        side: list[Any] = [rrb.TextDocumentView(origin="episode/instruction", name="instruction"),
                           rrb.TextDocumentView(origin="episode/status", name="this attempt")]
        if cams:
            side.append(rrb.Horizontal(*cams))
        side.append(rrb.TextLogView(origin="episode/log", name="log"))
        return rrb.Blueprint(rrb.Horizontal(rrb.Spatial3DView(origin="world", name="scene"),
                                            rrb.Vertical(*side), column_shares=[3, 2]),
                             collapse_panels=False)

    # ------------------------------------------------------------------ logging API
    def set_objects(self, labels: Sequence[str], target_indices: Sequence[int] = ()) -> None:
        """Name the scene objects for the segmentation view (class id = object index + 1)."""
        targets = {int(i) for i in target_indices}
        colours = _object_palette(len(labels))
        classes = [rr.AnnotationInfo(id=0, label="table / robot", color=BACKGROUND_COLOUR)]
        classes += [rr.AnnotationInfo(id=i + 1, label=f"{i}: {lab}" + (" (target)" if i in targets else ""),
                                      color=tuple(int(c) for c in colours[i])) for i, lab in enumerate(labels)]
        self._stream.log("world/cloud/segmentation", rr.AnnotationContext(classes), static=True)

    def log_instruction(self, instruction: str, details: str = "") -> None:
        """The instruction (static), with optional markdown ``details`` below it."""
        text = f"## {instruction}\n\n{details}" if details else f"## {instruction}"
        self._stream.log("episode/instruction", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN),
                         static=True)

    def log_observation(self, attempt: int, obs: Mapping[str, Any]) -> None:
        """The observation at ``attempt`` (see the module docstring): cloud, per-camera RGB and depth.

        ``obs`` is a graspenvs observation (``points``, ``rgb``, ``valid``, optional ``segmentation``).
        """
        self._stream.set_time("attempt", sequence=int(attempt))
        points = np.asarray(obs["points"], dtype=np.float32)
        rgb = np.asarray(obs["rgb"], dtype=np.uint8)
        valid = np.asarray(obs["valid"]) > 0
        self._stream.log("world/cloud/rgb", rr.Points3D(points[valid], colors=rgb[valid], radii=CLOUD_RADIUS))
        if "segmentation" in obs:
            cls = (np.asarray(obs["segmentation"])[valid] + 1).clip(0).astype(np.uint16)
            self._stream.log("world/cloud/segmentation", rr.Points3D(points[valid], class_ids=cls,
                                                                     radii=CLOUD_RADIUS))
        offset = 0
        for cam in self.cameras:
            n = cam.width * cam.height
            sl = slice(offset, offset + n)
            offset += n
            if offset > len(points):
                raise ValueError(f"observation has {len(points)} points, fewer than the cameras' pixels")
            base = f"world/cameras/{cam.name}"
            self._stream.log(f"{base}/rgb", rr.Image(rgb[sl].reshape(cam.height, cam.width, 3)))
            world2cam = np.linalg.inv(cam.cam2world)
            z = points[sl].astype(np.float64) @ world2cam[2, :3] + world2cam[2, 3]
            depth = np.where(valid[sl] & (z > 0), z, 0.0).astype(np.float32).reshape(cam.height, cam.width)
            self._stream.log(f"{base}/depth", rr.DepthImage(depth, meter=1.0))

    def log_poses(self, attempt: int, poses: PoseSet, chosen: int | None = None,
                  outcome: Outcome | None = None) -> None:
        """All ``poses`` coloured by score, and ``poses[chosen]`` highlighted.

        Grasps (TCP poses) are drawn as gripper wireframes; place candidates (a
        :class:`graspenvs.place_set.PlaceSet`: where the held object's centre should rest) as points
        on the target surface. ``outcome`` colours the chosen pose (see the module docstring);
        hovering one in the viewer shows its index and score.
        """
        self._stream.set_time("attempt", sequence=int(attempt))
        if getattr(poses, "kinds", None) is not None:
            self._log_places(poses, chosen, outcome)
            return
        widths = getattr(poses, "widths", None)
        frames = gripper_wireframes(poses.positions, poses.quats_wxyz, widths)
        scores = np.asarray(poses.scores, dtype=np.float64).reshape(len(frames))
        extra: dict[str, Any] = {"score": scores}
        object_ids = getattr(poses, "object_ids", None)
        if object_ids is not None:
            extra["object"] = np.asarray(object_ids, dtype=np.int64).reshape(len(frames))
        self._stream.log("world/poses/proposed",
                         rr.LineStrips3D(frames, colors=_score_colours(scores), radii=PROPOSED_RADIUS),
                         rr.AnyValues(**extra))
        if chosen is None:
            self._stream.log("world/poses/chosen", rr.Clear(recursive=False))
            return
        if not 0 <= chosen < len(frames):
            raise IndexError(f"chosen={chosen} is not an index into {len(frames)} poses")
        label = f"#{chosen}  score {scores[chosen]:.3g}"
        self._stream.log("world/poses/chosen",
                         rr.LineStrips3D(frames[chosen: chosen + 1], colors=[OUTCOME_COLOURS[outcome]],
                                         radii=CHOSEN_RADIUS, labels=[label], show_labels=True))

    def _log_places(self, places, chosen: int | None, outcome: Outcome | None) -> None:
        pos = np.asarray(places.positions, dtype=np.float32)
        scores = np.asarray(places.scores, dtype=np.float64).reshape(len(pos))
        labels = [f"#{i} {k} obj {o}" for i, (k, o) in enumerate(zip(places.kinds, places.object_ids))]
        self._stream.log("world/poses/proposed", rr.Points3D(pos, colors=_score_colours(scores), radii=PLACE_RADIUS,
                                                             labels=labels))
        if chosen is None:
            self._stream.log("world/poses/chosen", rr.Clear(recursive=False))
            return
        if not 0 <= chosen < len(pos):
            raise IndexError(f"chosen={chosen} is not an index into {len(pos)} poses")
        # the chosen spot, and a line up to where the object is released from
        spot = pos[chosen]
        self._stream.log("world/poses/chosen",
                         rr.LineStrips3D([[spot, spot + [0.0, 0.0, 0.12]]], colors=[OUTCOME_COLOURS[outcome]],
                                         radii=CHOSEN_RADIUS, labels=[f"place {labels[chosen]}"], show_labels=True))

    def clear_poses(self, attempt: int) -> None:
        """No poses shown from ``attempt`` on (e.g. over the final scene)."""
        self._stream.set_time("attempt", sequence=int(attempt))
        for leaf in ("proposed", "chosen"):  # flat clears: rerun deprecates recursive ones
            self._stream.log(f"world/poses/{leaf}", rr.Clear(recursive=False))

    def log_attempt(self, attempt: int, summary: str, details: str = "", outcome: Outcome | None = None) -> None:
        """One log line ``summary`` and the status document (``summary`` + markdown ``details``)."""
        self._stream.set_time("attempt", sequence=int(attempt))
        level = {"success": rr.TextLogLevel.INFO, "partial": rr.TextLogLevel.WARN,
                 "failure": rr.TextLogLevel.ERROR}.get(outcome or "", rr.TextLogLevel.INFO)
        self._stream.log("episode/log", rr.TextLog(summary, level=level))
        text = f"### {summary}\n\n{details}" if details else f"### {summary}"
        self._stream.log("episode/status", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN))

    def close(self) -> None:
        """Flush and finalise the file (idempotent)."""
        if not self._closed:
            self._stream.flush()
            self._stream.disconnect()
            self._closed = True

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---------------------------------------------------------------------- the rollout observer
class RerunObserver:
    """:class:`~eval.observer.EpisodeObserver` writing ``out_dir/<episode key>.rrd`` per episode."""

    def __init__(self, out_dir: str | Path, env: gym.Env):
        self.out_dir = Path(out_dir)
        self.env = env
        self._rec: EpisodeRecorder | None = None
        self._labels: list[str] = []
        self._step = 0  # env steps so far: grasp attempts, then the place of a pick-n-place episode
        self.last_path: Path | None = None

    def on_reset(self, obs, info, spec) -> None:
        if self._rec is not None:
            self._rec.close()
        self._labels = object_labels(self.env, info)
        self._step = 0
        path = artefact_path(self.out_dir, spec.key, ".rrd")
        self._rec = EpisodeRecorder(path, name=spec.key, cameras=camera_params(self.env),
                                    object_labels=self._labels, target_indices=info.get("target_indices", ()))
        self.last_path = path
        targets = ", ".join(f"{i}: {self._labels[i]}" for i in info.get("target_indices", ())
                            if i < len(self._labels))
        self._rec.log_instruction(
            str(obs.get("instruction", info.get("instruction", ""))),
            f"episode `{spec.key}` · task {spec.task} · split {spec.split} · seed {spec.seed}\n\n"
            f"objects on the table: {info.get('objects_initial', '?')} · acceptable targets: {targets or '?'}")
        self._rec.log_observation(1, obs)
        self._rec.log_attempt(1, "episode start")

    def on_step(self, obs_before, proposals, choice, obs_after, info, attempt_record) -> None:
        assert self._rec is not None, "on_step before on_reset"
        self._step += 1  # not info["attempts"]: a pick-n-place's place step does not count as an attempt
        k = self._step
        outcome, what = describe_attempt(attempt_record, self._labels)
        self._rec.log_poses(k, proposals, chosen=int(choice), outcome=outcome)
        chosen_obj = int(attempt_record.get("chosen_object", -1))
        aimed = f"object {chosen_obj}: {self._labels[chosen_obj]}" if 0 <= chosen_obj < len(self._labels) else "?"
        score = float(np.asarray(proposals.scores)[choice])
        self._rec.log_attempt(
            k, f"attempt {k}: {what}",
            f"chose pose #{choice} of {len(proposals)} (score {score:.3g}), aimed at {aimed}\n\n"
            f"primitive {attempt_record.get('primitive_s', '?')} s · proposer {attempt_record.get('propose_s', '?')} s",
            outcome=outcome)
        self._rec.log_observation(k + 1, obs_after)

    def on_end(self, record) -> None:
        assert self._rec is not None, "on_end before on_reset"
        end = self._step + 1
        self._rec.clear_poses(end)
        verdict = "success" if record["success"] else "failure"
        self._rec.log_attempt(
            end, f"episode {verdict}: {record['termination']} after {record['attempts']} attempt(s)",
            f"objects removed {record['objects_removed']} of {record['objects_initial']} · "
            f"wall time {record['wall_time_s']} s", outcome=verdict)
        self._rec.close()
        self._rec = None
