"""The gymnasium face of the ManiSkill tasks: numpy, unbatched, fixed-shape spaces.

``gym.make("graspenvs/ClutterPick-v0", **kwargs)`` builds :class:`ClutterPickEnv` with CPU defaults
and wraps it in :class:`GraspEnvWrapper`; likewise ``ClutterPlace-v0`` and ``ClutterPickPlace-v0``.
``gym.make_vec(id, num_envs=N, **kwargs)`` gives N of them in worker processes
(:func:`make_vector_env`, the ids' vector entry point), as does ``vectorization_mode="async"``.

Processes: SAPIEN's renderer does not survive ``fork`` (a forked child's first camera picture never
returns). So the first simulator built in a process makes ``forkserver`` that process's default
multiprocessing start method when the program has not chosen one (Python 3.14's default on Linux),
which is what Gymnasium's ``AsyncVectorEnv`` uses when given no ``context``; and a simulator asked for
in a child forked after that is refused with an error saying what to do, instead of hanging.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import string
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector.utils import read_from_shared_memory

from graspenvs.grasp_primitive import pose_action_space
from graspenvs.tasks.clutter_base import CLOUD_HIGH, CLOUD_LOW

INSTRUCTION_MAX_LENGTH = 200
# sorted, so that every process numbers the characters alike (Gymnasium's shared memory for Text
# observations sends character indices between processes)
INSTRUCTION_CHARSET = "".join(sorted(set(string.ascii_letters + string.digits + " ,.'-/&")))
POINT_LIMIT = 10.0  # m: point coordinates are clipped to ±this (pixels that see nothing lie far away)
MAX_SCENE_OBJECTS = 1024  # upper bound of segmentation indices in the observation space


# Wall-clock timings differ run to run: the wrapper moves them out of ``info`` (into
# ``GraspEnvWrapper.last_timing``) so that the same seed and actions give identical infos.
WALL_CLOCK_KEYS = frozenset({"attempt_time_s", "place_time_s"})

class InstructionText(spaces.Text):
    """The instruction's ``Text`` space. In a Gymnasium ``AsyncVectorEnv`` with shared memory (its
    default) the batch of instructions is read from the shared memory at each step
    (:class:`SharedTexts`); Gymnasium's reader for ``Text`` returns the strings present when the vector
    env was built (blank ones)."""


class SharedTexts(Sequence):
    """The current strings of a shared-memory ``Text`` batch; a deep copy (what ``AsyncVectorEnv``
    returns with ``copy=True``) is a plain tuple of them."""

    def __init__(self, space: spaces.Text, shared_memory: Any, n: int):
        self._space, self._memory, self._n = space, shared_memory, n

    def _rows(self) -> np.ndarray:
        return np.frombuffer(self._memory.get_obj(), dtype=np.int32).reshape(self._n, self._space.max_length)

    def __len__(self) -> int:
        return self._n

    def __getitem__(self, i):
        if isinstance(i, slice):
            return tuple(self)[i]
        chars, limit = self._space.character_list, len(self._space.character_set)
        return "".join(chars[v] for v in self._rows()[i] if v < limit)

    def __eq__(self, other: object) -> bool:
        return tuple(self) == (tuple(other) if isinstance(other, Sequence) else other)

    def __hash__(self) -> int:
        return hash(tuple(self))

    def __repr__(self) -> str:
        return repr(tuple(self))

    def __deepcopy__(self, memo: dict) -> tuple[str, ...]:
        return tuple(self)


@read_from_shared_memory.register(InstructionText)
def _read_instruction_texts(space: InstructionText, shared_memory: Any, n: int = 1) -> SharedTexts:
    return SharedTexts(space, shared_memory, n)


RENDER_MODES = ("rgb_array", "human")
RENDER_FPS = 1  # one rendered frame per primitive (a grasp attempt takes ~2 s of simulated time)


def display_available() -> bool:
    """True when an X11 or Wayland display is reachable (``DISPLAY`` / ``WAYLAND_DISPLAY`` set)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def available_render_modes() -> list[str]:
    """``RENDER_MODES`` less ``"human"`` where no display is reachable."""
    return [m for m in RENDER_MODES if m != "human" or display_available()]


def check_render_mode(render_mode: str | None) -> None:
    """Refuse render modes the env cannot serve here, with what to do instead.

    ``"rgb_array"``: ``render()`` returns the third-person camera image, (512, 512, 3) uint8.
    ``"human"``: ``render()`` shows the scene in SAPIEN's viewer window and returns None; it needs a
    display. ``None``: no rendering (``render()`` warns and returns None, as gymnasium envs do).
    """
    if render_mode is None:
        return
    if render_mode not in RENDER_MODES:
        raise ValueError(f"render_mode must be one of {RENDER_MODES} or None, got {render_mode!r}")
    if render_mode == "human" and not display_available():
        raise RuntimeError(
            "render_mode='human' opens a viewer window, but no display is available (DISPLAY and "
            "WAYLAND_DISPLAY are unset). Use render_mode='rgb_array' and save the frames, or "
            "graspenvs-eval --video DIR / --record DIR to look at episodes afterwards.")


def cpu_defaults(kwargs: dict[str, Any]) -> dict[str, Any]:
    """Fill ManiSkill backend arguments for this machine (CPU physics; CPU rendering without CUDA)."""
    out = dict(kwargs)
    out.setdefault("sim_backend", "cpu")
    out.setdefault("render_backend", "gpu" if torch.cuda.is_available() else "cpu")
    out.setdefault("obs_mode", "pointcloud")
    if out["sim_backend"] not in ("cpu", "physx_cpu"):
        raise ValueError("graspenvs tasks hold one scene per env and run on sim_backend='cpu'")
    return out


class GraspEnvWrapper(gym.Wrapper):
    """Numpy / unbatched view of a graspenvs ManiSkill task.

    Observation (``spaces.Dict``), N = cameras × width × height points, world frame, metres:

    ============== ============== ============================================================
    key            shape / dtype  meaning
    ============== ============== ============================================================
    points         (N, 3) f32     fused camera point cloud (xyz)
    rgb            (N, 3) u8      colour of each point
    valid          (N,) i8        1 where the point is a real surface inside the workspace
    segmentation   (N,) i64       scene object index of each point, -1 for table/robot/none
                                  (**privileged**; drop it with ``privileged=False``)
    qpos           (9,) f32       robot joints (7 arm, 2 fingers)
    tcp_pose       (7,) f32       TCP pose [x, y, z, qw, qx, qy, qz]
    instruction    Text           the language instruction
    ============== ============== ============================================================

    Action: ``Box(8)``: a grasp ``[x, y, z, qw, qx, qy, qz, width]`` (see :class:`ClutterPickEnv`), or
    in a place phase a pose for the held object (see :class:`ClutterPlaceEnv`); ``info["phase"]``.
    Every element of the box is a valid action: the quaternion is normalised (norm ≥ 1e-6), a place
    uses its twist about world z, and a pose the arm cannot reach is a failed attempt
    ("unreachable"); ``info["executed_action"]`` is the action as executed. NaN / inf, a zero
    quaternion or a pose outside the box raise ``ValueError`` and change nothing.

    ``reset`` returns the task's ``task_info()`` as ``info``. ``info`` holds no wall-clock values
    (so equal seeds and actions give equal infos); the primitive's wall time is in
    :attr:`last_timing` (``attempt_time_s``, ``place_time_s``).

    Rendering (``render_mode`` at ``gym.make``): ``"rgb_array"`` → ``render()`` returns the
    third-person camera as (512, 512, 3) uint8; ``"human"`` → SAPIEN's viewer window (needs a
    display), ``render()`` returns None; ``None`` → ``render()`` warns and returns None.
    ``metadata["render_fps"]`` is 1: one frame per primitive is the natural rate.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": list(RENDER_MODES), "render_fps": RENDER_FPS}

    def __init__(self, env: gym.Env, privileged: bool = True):
        super().__init__(env)
        self.privileged = privileged
        # The render modes this machine can serve ("human" needs a display; see check_render_mode).
        self.metadata = {**self.metadata, "render_modes": available_render_modes()}
        self.last_timing: dict[str, float] = {}
        base = env.unwrapped
        n = base.num_cameras * base.camera_width * base.camera_height
        obs_spaces: dict[str, spaces.Space] = {
            "points": spaces.Box(-POINT_LIMIT, POINT_LIMIT, (n, 3), np.float32),
            "rgb": spaces.Box(0, 255, (n, 3), np.uint8),
            "valid": spaces.MultiBinary(n),
            "qpos": spaces.Box(-2 * np.pi, 2 * np.pi, (9,), np.float32),
            "tcp_pose": spaces.Box(-POINT_LIMIT, POINT_LIMIT, (7,), np.float32),
            "instruction": InstructionText(INSTRUCTION_MAX_LENGTH, min_length=0, charset=INSTRUCTION_CHARSET),
        }
        if privileged:
            obs_spaces["segmentation"] = spaces.Box(-1, MAX_SCENE_OBJECTS - 1, (n,), np.int64)
        self.observation_space = spaces.Dict(obs_spaces)
        self.action_space = pose_action_space()

    def _convert(self, obs: dict) -> dict[str, Any]:
        base = self.env.unwrapped
        pc = obs["pointcloud"]
        xyzw = pc["xyzw"][0].cpu().numpy()
        pts = np.clip(xyzw[:, :3], -POINT_LIMIT, POINT_LIMIT).astype(np.float32)
        valid = (xyzw[:, 3] > 0) & np.all(pts > CLOUD_LOW, axis=1) & np.all(pts < CLOUD_HIGH, axis=1)
        out = {
            "points": pts,
            "rgb": pc["rgb"][0].cpu().numpy().astype(np.uint8),
            "valid": valid.astype(np.int8),
            "qpos": obs["agent"]["qpos"][0].cpu().numpy().astype(np.float32),
            "tcp_pose": obs["extra"]["tcp_pose"][0].cpu().numpy().astype(np.float32),
            "instruction": base.instruction_text,
        }
        if self.privileged:
            seg = base.segmentation_to_index(pc["segmentation"][0, :, 0].cpu().numpy())
            seg[~valid] = -1
            out["segmentation"] = seg
        return out

    def _split_timing(self, info: dict[str, Any]) -> dict[str, Any]:
        self.last_timing = {k: float(info[k]) for k in WALL_CLOCK_KEYS if k in info}
        return {k: v for k, v in info.items() if k not in WALL_CLOCK_KEYS}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, _ = self.env.reset(seed=seed, options=options)
        return self._convert(obs), self._split_timing(self.env.unwrapped.task_info())

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(np.asarray(action))
        info = self._split_timing(info)
        return self._convert(obs), float(reward[0]), bool(terminated[0]), bool(truncated[0]), info

    def render(self) -> np.ndarray | None:
        """The third-person view as (H, W, 3) uint8 for ``"rgb_array"``; None otherwise (see class doc)."""
        mode = self.env.unwrapped.render_mode
        if mode is None:
            gym.logger.warn("render() called without a render_mode: pass render_mode='rgb_array' "
                            "(or 'human' with a display) to gym.make")
            return None
        frame = self.env.render()
        if mode == "human":
            return None  # the viewer window shows the frame
        if isinstance(frame, torch.Tensor):
            frame = frame.cpu().numpy()
        return None if frame is None else np.asarray(frame)[0]


@dataclass(frozen=True)
class CameraParams:
    """One observation camera, OpenCV convention (x right, y down, z forward), metres.

    The fused cloud of the observation holds the cameras' pixels in the order of
    :func:`camera_params`, each camera's ``height × width`` pixels row-major, so
    ``obs["rgb"][k*h*w:(k+1)*h*w].reshape(h, w, 3)`` is camera ``k``'s image.
    """

    name: str
    width: int
    height: int
    intrinsic: np.ndarray  # (3, 3) pixel-from-camera matrix K
    cam2world: np.ndarray  # (4, 4) camera pose in the world frame


def camera_params(env: gym.Env) -> list[CameraParams]:
    """The observation cameras of a graspenvs env (fixed for an episode; read them after ``reset``)."""
    base = env.unwrapped
    out = []
    for name, p in base.get_sensor_params().items():
        world2cam = np.eye(4)
        world2cam[:3] = p["extrinsic_cv"][0].cpu().numpy()
        out.append(CameraParams(name, int(base.camera_width), int(base.camera_height),
                                p["intrinsic_cv"][0].cpu().numpy().astype(np.float64), np.linalg.inv(world2cam)))
    return out


def current_observation(env: gym.Env) -> dict[str, Any]:
    """The graspenvs observation (the wrapper's numpy arrays) of the env as it is now, without stepping:
    a fresh camera capture of the current state."""
    wrapper = env
    while not isinstance(wrapper, GraspEnvWrapper):
        wrapper = wrapper.env
    return wrapper._convert(env.unwrapped.get_obs())


FORKED_SIMULATOR_MESSAGE = (
    "this process was forked from one that had built a graspenvs simulator, and SAPIEN's renderer does not "
    "survive fork (the first camera picture would never return). Start simulator processes with the "
    "'forkserver' or 'spawn' method: gym.make_vec(env_id, num_envs=N) (graspenvs registers a vector entry "
    "point), gym.make_vec(..., vectorization_mode='async', vector_kwargs={'context': 'forkserver'}), "
    "graspenvs.gym_env.make_vector_env, or SB3's SubprocVecEnv(..., start_method='forkserver')")
_process_state = {"simulator_built": False, "forked_after_simulator": False}


def _mark_forked_child() -> None:
    _process_state["forked_after_simulator"] = True


def guard_process_start() -> None:
    """Call before building a simulator: refuse in a child forked after one was built (module doc);
    on the first build in a process, register the fork hook and make ``forkserver`` the default start
    method if the program has not chosen one."""
    if _process_state["forked_after_simulator"]:
        raise RuntimeError(FORKED_SIMULATOR_MESSAGE)
    if not _process_state["simulator_built"]:
        _process_state["simulator_built"] = True
        os.register_at_fork(after_in_child=_mark_forked_child)
        if mp.get_start_method(allow_none=True) is None and "forkserver" in mp.get_all_start_methods():
            mp.set_start_method("forkserver")


def make_clutter_pick(privileged: bool = True, **kwargs) -> gym.Env:
    """Entry point of ``graspenvs/ClutterPick-v0`` (keyword arguments: see :class:`ClutterPickEnv`)."""
    from graspenvs.tasks.clutter_pick import ClutterPickEnv

    check_render_mode(kwargs.get("render_mode"))
    guard_process_start()
    return GraspEnvWrapper(ClutterPickEnv(**cpu_defaults(kwargs)), privileged=privileged)


def make_clutter_place(privileged: bool = True, **kwargs) -> gym.Env:
    """Entry point of ``graspenvs/ClutterPlace-v0`` (keyword arguments: see :class:`ClutterPlaceEnv`)."""
    from graspenvs.tasks.clutter_place import ClutterPlaceEnv

    check_render_mode(kwargs.get("render_mode"))
    guard_process_start()
    return GraspEnvWrapper(ClutterPlaceEnv(**cpu_defaults(kwargs)), privileged=privileged)


def make_clutter_pickplace(privileged: bool = True, **kwargs) -> gym.Env:
    """Entry point of ``graspenvs/ClutterPickPlace-v0`` (keyword arguments: see :class:`ClutterPickPlaceEnv`)."""
    from graspenvs.tasks.clutter_pickplace import ClutterPickPlaceEnv

    check_render_mode(kwargs.get("render_mode"))
    guard_process_start()
    return GraspEnvWrapper(ClutterPickPlaceEnv(**cpu_defaults(kwargs)), privileged=privileged)


def make_vector_env(env_id: str = "graspenvs/ClutterPick-v0", num_envs: int = 2, **kwargs) -> gym.vector.VectorEnv:
    """``num_envs`` copies of ``env_id``, one simulator per worker process (forkserver start).

    What ``gym.make_vec(env_id, num_envs=N, **kwargs)`` returns (the ids' vector entry point).
    ManiSkill's CPU backend holds one scene per env, so parallelism is across processes. Each worker
    uses ~0.7 GB of memory; on a 2-core machine more than 2 workers do not go faster. A script that
    makes one needs the ``if __name__ == "__main__":`` guard (workers import the main module).
    """
    if num_envs < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}")

    def factory():
        import graspenvs  # noqa: F401  (registers the ids in the worker)

        return gym.make(env_id, **kwargs)

    return gym.vector.AsyncVectorEnv([factory] * num_envs, shared_memory=False, context="forkserver")


def _vector_entry_point(env_id: str):
    def make(num_envs: int = 1, **kwargs) -> gym.vector.VectorEnv:
        return make_vector_env(env_id, num_envs, **kwargs)

    make.__doc__ = f"``gym.make_vec({env_id!r}, num_envs, **kwargs)``: :func:`make_vector_env`."
    return make


make_clutter_pick_vector = _vector_entry_point("graspenvs/ClutterPick-v0")
make_clutter_place_vector = _vector_entry_point("graspenvs/ClutterPlace-v0")
make_clutter_pickplace_vector = _vector_entry_point("graspenvs/ClutterPickPlace-v0")
