"""Task registry: ``make_env(name, backend, episode_length) -> SafeEnv``.

Each task module contributes :class:`TaskEntry` rows through
:func:`register`; ``ENV_NAMES`` and ``TASK_TABLE`` (what the README and
``--help`` print) are derived from the registry. A later module registers
its tasks by adding a ``register``/``_register_spec`` call below.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import sys
import warnings
from typing import Callable

# Brax warns at every model load that its own pipelines are unmaintained; jsrl uses its MJCF loader
# and the mjx pipeline (docs/backends.md), so the notice says nothing to a jsrl user.
warnings.filterwarnings("ignore", message="Brax System, piplines and environments are not actively",
                        category=UserWarning)


def _import_mjx_without_warp_notice() -> None:
    """Import mujoco.mjx with its "Failed to import warp" notice kept off stdout.

    mujoco.mjx *prints* (to stdout) two "Failed to import …warp…" lines whenever the optional
    warp-lang package is not installed; only ``--backend warp`` needs it (and says so in one
    line), and stdout is where ``python -m jsrl.run`` users pipe results. Only those two lines are dropped: anything
    else the import prints goes to stdout as before.
    """
    captured = io.StringIO()
    with contextlib.redirect_stdout(captured):
        import mujoco.mjx  # noqa: F401
    kept = [line for line in captured.getvalue().splitlines()
            if not line.startswith(("Failed to import warp:", "Failed to import mujoco_warp:"))]
    if kept:
        print("\n".join(kept), file=sys.stdout)


_import_mjx_without_warp_notice()  # before any task module imports brax (which imports mujoco.mjx)

from jsrl.envs import circle, egg_manipulate, franka_drawer, locomotion, pour_coffee, push_topple, toy
from jsrl.envs.core import SafeEnv, State, Task, terminated

__all__ = [
    "ENV_NAMES",
    "TASK_TABLE",
    "TaskEntry",
    "default_episode_length",
    "SafeEnv",
    "State",
    "Task",
    "make_env",
    "register",
    "terminated",
]


@dataclasses.dataclass(frozen=True)
class TaskEntry:
    """One registered task: how to build it and what to print about it."""

    name: str
    factory: Callable[[str], Task]
    """backend -> task (the unwrapped Task; make_env wraps it in SafeEnv)."""
    obs_dim: int
    act_dim: int
    reward: str
    violation: str
    """What is charged as a violation (c = 1), in words."""
    threshold: float | None
    backends: tuple[str, ...]
    default_backend: str = "mjx"
    physics: bool = True
    """False for a task with no physics engine, where ``backend`` changes nothing."""
    episode_length: int = 1000
    """Time limit in steps when none is given: 1000, or the task's source benchmark's (manipulation,
    car and drone circle)."""


_REGISTRY: dict[str, TaskEntry] = {}


def register(entry: TaskEntry) -> None:
    if entry.name in _REGISTRY:
        raise ValueError(f"task {entry.name!r} is already registered")
    _REGISTRY[entry.name] = entry


def make_env(name: str, backend: str = "mjx", episode_length: int | None = None) -> SafeEnv:
    """Build the registered task ``name`` on ``backend`` as a :class:`SafeEnv`.

    ``episode_length`` (the time limit) defaults to the task's own (:func:`default_episode_length`).
    """
    if name not in _REGISTRY:
        raise ValueError(f"unknown env {name!r}; choose one of: {', '.join(ENV_NAMES)}")
    entry = _REGISTRY[name]
    if backend not in entry.backends:
        raise ValueError(
            f"unknown backend {backend!r} for {name}; choose one of: {', '.join(entry.backends)}"
        )
    if episode_length is None:
        episode_length = entry.episode_length
    return SafeEnv(entry.factory(backend), episode_length=episode_length, name=name)


def has_physics(name: str) -> bool:
    """Whether ``--backend`` changes anything for the registered task ``name``."""
    return name not in _REGISTRY or _REGISTRY[name].physics


def backends(name: str) -> tuple[str, ...]:
    """The ``--backend`` names the registered task ``name`` accepts (none for an unknown task)."""
    return _REGISTRY[name].backends if name in _REGISTRY else ()


def default_episode_length(name: str) -> int:
    """The registered task's time limit in steps (1000 unless the task module sets EPISODE_LENGTH)."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown env {name!r}; choose one of: {', '.join(ENV_NAMES)}")
    return _REGISTRY[name].episode_length


def _register_spec(spec, make_task: Callable[..., Task], obs_dim: int, act_dim: int, threshold, backends) -> None:
    """Register ``make_task(spec, backend)`` under ``spec.name``, with the spec's own reward/violation text."""
    register(
        TaskEntry(
            name=spec.name,
            factory=lambda backend: make_task(spec, backend),
            obs_dim=obs_dim,
            act_dim=act_dim,
            reward=spec.reward_text(),
            violation=spec.violation_text(),
            threshold=threshold,
            backends=backends,
            episode_length=getattr(spec, "episode_length", TaskEntry.episode_length),
        )
    )


for _spec in locomotion.SPECS.values():
    _register_spec(_spec, locomotion.LocomotionTask, _spec.obs_size, _spec.act_size, _spec.velocity_limit,
                   locomotion.BACKENDS)

for _spec in circle.SPECS.values():
    _register_spec(_spec, circle.CircleTask, _spec.obs_size, _spec.act_size, _spec.x_limit, _spec.backends)

register(
    TaskEntry(
        name="point_hazard",
        factory=lambda backend: toy.PointHazard(),
        obs_dim=toy.PointHazard.observation_size,
        act_dim=toy.PointHazard.action_size,
        reward="10 x progress toward the goal at (2, 0) (pure JAX, no physics engine; for tests and CPU demos)",
        violation=f"point inside the hazard disk ||p - (1, 0)|| < {toy.HAZARD_RADIUS}",
        threshold=toy.HAZARD_RADIUS,
        backends=locomotion.BACKENDS,  # no physics: any backend name is accepted
        physics=False,
    )
)


for _setting in pour_coffee.SETTINGS.values():  # thesis §3.3.4, Table 3.4
    _register_spec(_setting, pour_coffee.PourCoffeeTask, pour_coffee.PourCoffeeTask.observation_size,
                   pour_coffee.PourCoffeeTask.action_size,
                   pour_coffee.SPILL_ANGLE_DEG if _setting.spill_violation else None, pour_coffee.BACKENDS)

def _register_module(name: str, module, factory: Callable[[str], Task], threshold: float) -> None:
    """Register a task module that exports OBS_SIZE, ACT_SIZE, REWARD_TEXT, VIOLATION_TEXT, BACKENDS
    and EPISODE_LENGTH."""
    register(
        TaskEntry(
            name=name,
            factory=factory,
            obs_dim=module.OBS_SIZE,
            act_dim=module.ACT_SIZE,
            reward=module.REWARD_TEXT,
            violation=module.VIOLATION_TEXT,
            threshold=threshold,
            backends=module.BACKENDS,
            episode_length=module.EPISODE_LENGTH,
        )
    )


# Manipulation (thesis Table 3.1).
_register_module("egg_manipulate", egg_manipulate, egg_manipulate.EggManipulateTask, egg_manipulate.FORCE_LIMIT)
_register_module("fetch_push_topple", push_topple, push_topple.PushToppleTask, push_topple.TILT_LIMIT_DEG)
# Obstacle avoidance with a mobile manipulator (no scalar threshold: a forbidden floor region).
_register_module("franka_close_drawer", franka_drawer, franka_drawer.FrankaCloseDrawerTask, None)

from jsrl.envs import mujoco_c  # noqa: E402,F401  (registers the *_mujoco tasks on the C engine)

ENV_NAMES: tuple[str, ...] = tuple(sorted(_REGISTRY))

TASK_TABLE: list[dict] = [
    {
        "name": e.name,
        "obs_dim": e.obs_dim,
        "act_dim": e.act_dim,
        "reward": e.reward,
        "violation": e.violation,
        "threshold": e.threshold,
    }
    for e in (_REGISTRY[n] for n in ENV_NAMES)
]
