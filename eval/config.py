"""One evaluation run's settings, typed: what ``graspenvs-eval`` parses, the matrix builds per cell,
and ``eval.train_rl`` builds for its held-out evaluation — all call :func:`eval.run.run_eval` with it."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from grasp_models.registry import DEFAULT_PROPOSER, proposer_preset, resolve_proposer
from graspenvs.cases import CASE_OBJECT_SETS, ENV_IDS, SPLITS
from policies.registry import LEARNED_POLICIES, resolve_policy

BENCHMARK_SEED = 1234       # A²'s seed; run r of a case uses seed BENCHMARK_SEED + r
DEFAULT_CAMERA_SIZE = 128   # pixels, camera width = height


@dataclass(frozen=True)
class EvalConfig:
    """Settings of one evaluation run (the CLI flags of the same names; see ``graspenvs-eval --help``).

    ``episodes`` None = the benchmark cases (``runs`` per case, ``max_cases`` first cases), else that
    many fresh scenes with seeds ``seed``, ``seed + 1``, …; ``num_objects`` None = the benchmark's
    objects per scene for the task and split; ``cases_dir`` None = the shipped cases, else a folder
    written by ``make-cases --out``; ``object_set`` None = the cases' (``procedural`` for fresh scenes);
    ``checkpoint`` only for the learned policies;
    ``executor`` ``"local"`` (``workers`` processes) or ``"ray"`` (``address`` None = a local Ray with
    ``workers`` CPUs, else the cluster there; :func:`graspenvs.executor.make_executor`). ``policy`` and
    ``proposer`` are registry names or plug-ins (``"package.module:factory"`` or an entry-point name,
    :mod:`graspenvs.plugins`); a plug-in policy gets ``checkpoint`` if one is given. ``proposer_set``
    overrides knobs of the proposer's preset (``{"refiner.pitch_tolerance": 0.05}``,
    :func:`grasp_models.presets.apply_overrides`; built-in proposers only).
    Invalid settings raise ``ValueError`` naming the field.
    """

    out: str
    task: str = "pick"
    split: str = "seen"
    policy: str = "oracle"
    proposer: str = DEFAULT_PROPOSER
    proposer_set: dict[str, Any] = field(default_factory=dict)
    checkpoint: str | None = None
    runs: int = 15
    max_cases: int | None = None
    episodes: int | None = None
    num_objects: int | None = None
    cases_dir: str | None = None
    object_set: str | None = None
    seed: int = BENCHMARK_SEED
    camera_size: int = DEFAULT_CAMERA_SIZE
    workers: int = 1
    executor: str = "local"
    address: str | None = None
    record: str | None = None
    video: str | None = None
    video_size: int = 320

    def __post_init__(self) -> None:
        for name, allowed in (("task", sorted(ENV_IDS)), ("split", list(SPLITS))):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")
        # Built-in names, import paths ("pkg.module:factory") or entry points; a plug-in is imported here
        # so that a typo fails before any worker starts.
        plugin_policy = resolve_policy(self.policy) is not None
        resolve_proposer(self.proposer)
        if self.proposer_set:
            try:
                proposer_preset(self.proposer, self.proposer_set)
            except ValueError as e:
                raise ValueError(f"set: {e}") from None
        for name in ("runs", "workers", "camera_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        for name in ("episodes", "max_cases", "num_objects"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                raise ValueError(f"{name.replace('_', '-')} must be >= 1 when given, got {getattr(self, name)}")
        if self.video_size < 64 or self.video_size % 16:
            raise ValueError(f"video-size must be a multiple of 16 and >= 64 (H.264 blocks), got {self.video_size}")
        if self.object_set is not None and self.object_set not in CASE_OBJECT_SETS:
            raise ValueError(f"object-set must be one of {list(CASE_OBJECT_SETS)}, got {self.object_set!r}")
        if self.cases_dir is not None and self.episodes is not None:
            raise ValueError("cases is for benchmark cases, episodes for fresh scenes: give one of them")
        if self.executor not in ("local", "ray"):
            raise ValueError(f"executor must be 'local' or 'ray', got {self.executor!r}")
        if self.address is not None and self.executor != "ray":
            raise ValueError("address is for the Ray executor (--executor ray)")
        if self.policy == "ppo" and self.checkpoint is None:
            raise ValueError("checkpoint is required for policy 'ppo': a PPO run's RUN/policy.pt (python -m eval.train_rl)")
        if self.checkpoint is not None and self.policy not in LEARNED_POLICIES and not plugin_policy:
            raise ValueError(f"checkpoint is for the learned policies {list(LEARNED_POLICIES)}, not {self.policy!r}")
