"""jsrl's tasks for Gymnasium users: ``make(name)`` -> ``gymnasium.Env``, ``make_vec(name, num_envs)`` ->
``gymnasium.vector.VectorEnv`` (all envs in one jitted call), both registered on import as ``jsrl/<name>``.

Observations and actions are float32 numpy arrays (actions in [-1, 1]); ``terminated`` is a violation
(c = 1), ``truncated`` the time limit, ``info["cost"]`` the step's c. The vector env autoresets in
Gymnasium's default ``AutoresetMode.NEXT_STEP``: the step after an episode ended ignores that env's
action, resets it and returns its first observation with reward 0, cost 0, terminated = truncated =
False. Env i of a vector env draws its reset keys exactly as a ``make(name)`` env seeded ``seed + i``
does, so it equals ``gymnasium.vector.SyncVectorEnv`` over such envs. Importing ``jsrl`` registers nothing.
"""

from __future__ import annotations

import functools

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from jsrl.envs import ENV_NAMES, make_env, terminated

__all__ = ["JsrlEnv", "JsrlVectorEnv", "default_backend", "make", "make_vec"]


def default_backend(name: str) -> str:
    """The backend a task runs on when none is named (``mujoco`` for the C tasks, else ``mjx``)."""
    from jsrl import envs

    if name not in ENV_NAMES:
        raise ValueError(f"unknown env {name!r}; choose one of: {', '.join(ENV_NAMES)}")
    return envs._REGISTRY[name].default_backend


def _zeros_like_result(fn):
    """A function with ``fn``'s output structure that computes nothing (a cond's untaken branch)."""
    return lambda *args: jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), jax.eval_shape(fn, *args))


@functools.lru_cache(maxsize=None)
def _programs(name: str, backend: str, episode_length: int | None):
    """(env, jitted reset, jitted step, jitted batched reset, jitted NEXT_STEP batched step), shared
    by every Gymnasium env of this task so that each compiles once per process."""
    env = make_env(name, backend, episode_length)
    v_reset = jax.vmap(env.reset)

    def vector_step(state, action, keys, autoreset):
        nxt = jax.vmap(env.step)(state, action)
        # Only when some env autoresets (a real branch: a C task's reset is a host call).
        fresh = jax.lax.cond(autoreset.any(), v_reset, _zeros_like_result(v_reset), keys)
        pick = lambda a, b: jnp.where(autoreset.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)  # noqa: E731
        out = jax.tree_util.tree_map(pick, fresh, nxt)
        zero = jnp.zeros_like(nxt.reward)
        return (out, out.obs, jnp.where(autoreset, zero, nxt.reward), jnp.where(autoreset, False, terminated(nxt) > 0),
                jnp.where(autoreset, False, nxt.info["truncation"] > 0), jnp.where(autoreset, zero, nxt.info["cost"]))

    return env, jax.jit(env.reset), jax.jit(env.step), jax.jit(v_reset), jax.jit(vector_step)


def _spaces(env):
    obs = gymnasium.spaces.Box(-np.inf, np.inf, (env.observation_size,), np.float32)
    act = gymnasium.spaces.Box(-1.0, 1.0, (env.action_size,), np.float32)
    return obs, act


def _key(rng: np.random.Generator) -> np.ndarray:
    """A JAX PRNG key (raw uint32 pair) drawn from a Gymnasium env's numpy generator."""
    return rng.integers(0, 2**32, size=2, dtype=np.uint32)


class JsrlEnv(gymnasium.Env):
    """One jsrl task as a ``gymnasium.Env`` (module doc)."""

    metadata = {"render_modes": []}

    def __init__(self, name: str, backend: str | None = None, episode_length: int | None = None):
        self.name = name
        self.backend = backend or default_backend(name)
        self.safe_env, self._reset, self._step, _, _ = _programs(name, self.backend, episode_length)
        self.observation_space, self.action_space = _spaces(self.safe_env)
        self._state = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._state = self._reset(jnp.asarray(_key(self.np_random)))
        return np.asarray(self._state.obs, np.float32), {}

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        self._state = s = self._step(self._state, jnp.asarray(action, jnp.float32))
        return (np.asarray(s.obs, np.float32), float(s.reward), bool(terminated(s) > 0),
                bool(s.info["truncation"] > 0), {"cost": float(s.info["cost"])})


class JsrlVectorEnv(VectorEnv):
    """``num_envs`` copies of a jsrl task stepped in one jitted call (module doc)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, name: str, num_envs: int = 1, backend: str | None = None, episode_length: int | None = None):
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.name = name
        self.num_envs = int(num_envs)
        self.backend = backend or default_backend(name)
        self.safe_env, _, _, self._v_reset, self._v_step = _programs(name, self.backend, episode_length)
        self.single_observation_space, self.single_action_space = _spaces(self.safe_env)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._rngs = None
        self._state = None
        self._autoreset = np.zeros(self.num_envs, bool)

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        super().reset(seed=seed if isinstance(seed, int) else None)
        seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else seed
        seeds = [None] * self.num_envs if seeds is None else list(seeds)
        if len(seeds) != self.num_envs:
            raise ValueError(f"{len(seeds)} seeds for {self.num_envs} envs")
        self._rngs = [seeding.np_random(s)[0] for s in seeds]
        self._state = self._v_reset(jnp.asarray(np.stack([_key(r) for r in self._rngs])))
        self._autoreset = np.zeros(self.num_envs, bool)
        return np.asarray(self._state.obs, np.float32), {}

    def step(self, actions):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        keys = np.zeros((self.num_envs, 2), np.uint32)
        for i in np.flatnonzero(self._autoreset):  # each env's own generator, as SyncVectorEnv's envs
            keys[i] = _key(self._rngs[i])
        self._state, obs, reward, term, trunc, cost = self._v_step(
            self._state, jnp.asarray(actions, jnp.float32), jnp.asarray(keys), jnp.asarray(self._autoreset))
        term, trunc = np.asarray(term), np.asarray(trunc)
        self._autoreset = term | trunc
        info = {"cost": np.asarray(cost, np.float64), "_cost": np.ones(self.num_envs, bool)}
        return np.asarray(obs, np.float32), np.asarray(reward, np.float64), term, trunc, info


def make(name: str, backend: str | None = None, episode_length: int | None = None) -> JsrlEnv:
    """The task ``name`` as a single ``gymnasium.Env``."""
    return JsrlEnv(name, backend, episode_length)


def make_vec(name: str, num_envs: int = 1, backend: str | None = None, episode_length: int | None = None
             ) -> JsrlVectorEnv:
    """``num_envs`` copies of the task ``name`` as one ``gymnasium.vector.VectorEnv``."""
    return JsrlVectorEnv(name, num_envs, backend, episode_length)


def _vector_entry(name: str, num_envs: int = 1, backend: str | None = None, episode_length: int | None = None,
                  **unused) -> JsrlVectorEnv:
    # gymnasium.make_vec passes the spec's kwargs (and max_episode_steps, which a jsrl task sets itself).
    return JsrlVectorEnv(name, num_envs, backend, episode_length)


for _name in ENV_NAMES:
    if f"jsrl/{_name}" not in gymnasium.registry:
        gymnasium.register(id=f"jsrl/{_name}", entry_point=JsrlEnv, vector_entry_point=_vector_entry,
                           kwargs={"name": _name}, disable_env_checker=False)
