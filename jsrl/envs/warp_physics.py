"""``--backend warp``: MuJoCo Warp (``mjx.step`` with ``impl="warp"``) behind brax's pipeline interface.

A task builds its brax ``System`` as for ``mjx`` and hands it to :class:`WarpPipeline`, which steps
the same MuJoCo model (the System's solver options included) through MuJoCo Warp: the full solver,
its loop inside Warp kernels (CUDA graphs on a GPU) instead of XLA ``while`` loops. The pipeline
state is a brax MJX state whose Warp contact buffers, shared by all worlds, are left out
(:func:`strip`), so every leaf is per world and a batch of states can be vmapped, selected with
``jnp.where`` and checkpointed like MJX's. :func:`_batched` re-attaches buffers sized for the whole
batch, whatever the nesting of ``vmap``. docs/backends.md states what is equal to ``mjx``.
"""

from __future__ import annotations

import atexit
import copy
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from brax.base import Motion, Transform
from brax.mjx.base import State as MjxState
from mujoco import mjx

__all__ = ["WARP_MISSING", "WarpPipeline", "WarpUnavailable", "require_warp", "strip", "warp_installed"]

WARP_MISSING = "--backend warp needs warp-lang: pip install 'jsrl[warp]'"


class WarpUnavailable(ValueError):
    """warp-lang is not importable (a ValueError, so the CLI prints it as one ``error:`` line)."""


def warp_installed() -> bool:
    import mujoco.mjx.warp as mjxw

    return bool(mjxw.WARP_INSTALLED)


def require_warp() -> None:
    """Raise :class:`WarpUnavailable` without warp-lang; keep Warp's banners off stdout."""
    if not warp_installed():
        raise WarpUnavailable(WARP_MISSING)
    _configure_once()


@functools.cache
def _configure_once() -> None:
    import warp

    atexit.register(_finish_pending_work)
    # Its "Warp initialized" banner and a "Module ... load" line per kernel are info logs on stdout.
    warp.config.log_level = max(warp.config.log_level, warp.LOG_WARNING)


def _finish_pending_work() -> None:
    """Wait for every computation still running: on the CPU a Warp kernel call runs Python, and
    one still pending while the interpreter shuts down never gets the lock it needs (a hang)."""
    for x in jax.live_arrays():
        try:
            x.block_until_ready()
        except Exception:  # an array already deleted, or one whose computation failed: nothing to wait for
            pass


def _shared_fields() -> tuple[str, ...]:
    """DataWarp's array fields that hold all worlds at once (contacts, their counters)."""
    from mujoco.mjx.warp import types as wtypes

    return tuple(sorted(wtypes.DATA_NON_VMAP))


def strip(data):
    """``data`` without the buffers all worlds share (None in their place): only per-world leaves."""
    impl = data._impl
    gone = {k: None for k in _shared_fields() if isinstance(getattr(impl, k), (jax.Array, np.ndarray))}
    return data.replace(_impl=impl.replace(**gone))


def mj_model_of(sys) -> "mujoco.MjModel":  # noqa: F821
    """A copy of ``sys.mj_model`` carrying ``sys.opt``'s solver options (tasks set them on ``sys``)."""
    mj = copy.deepcopy(sys.mj_model)
    for f in type(sys.opt).fields():
        if f.name.startswith("_") or not hasattr(mj.opt, f.name):
            continue
        value = np.asarray(getattr(sys.opt, f.name))
        current = getattr(mj.opt, f.name)
        if isinstance(current, np.ndarray):
            current[...] = value
        else:
            setattr(mj.opt, f.name, type(current)(value))
    return mj


def _without_iteration_warnings(model):
    """``model`` whose kernels do not print (on stdout, every step) that the solver used all its
    iterations: MJX stops there silently, and tasks on brax's 1-iteration setting always do.
    Buffer overflows (contacts, constraint rows) are still reported."""
    from mujoco.mjx.warp import mujoco_warp as mjwp

    limits = int(mjwp.OverflowType.ITERATIONS | mjwp.OverflowType.LS_ITERATIONS)
    impl = model.opt._impl
    return model.replace(opt=model.opt.replace(_impl=impl.replace(warn_overflow=int(impl.warn_overflow) & ~limits)))


def _world_sizes(mj, jax_model) -> tuple[int, int]:
    """(contacts, constraint rows) to allocate per world: MuJoCo Warp's default guess, raised to
    MJX's own static counts for this model where those are larger."""
    warp_default = mjx.make_data(mj, impl="warp")._impl
    jax_data = mjx.make_data(jax_model, impl="jax")._impl
    return max(warp_default.naconmax, int(jax_data.ncon)), max(warp_default.njmax, int(jax_data.nefc))


class WarpPipeline:
    """brax's pipeline interface (``init``, ``step``) on MuJoCo Warp for one model.

    ``sys`` (the task's brax System) fixes the model and its options; the ``sys`` that brax later
    passes to ``init``/``step`` is ignored. ``nconmax`` contacts per world are allocated (shared
    across the batch, as MuJoCo Warp does) and ``njmax`` constraint rows per world.
    """

    def __init__(self, sys):
        require_warp()
        self.mj_model = mj_model_of(sys)
        self.model = _without_iteration_warnings(mjx.put_model(self.mj_model, impl="warp"))
        self.body_rootid = np.asarray(sys.body_rootid)
        self.nconmax, self.njmax = _world_sizes(self.mj_model, sys)
        self.template = strip(self._make_data(1))
        leaves, self._treedef = jax.tree.flatten(self.template)
        self._world_ndim = [np.ndim(x) for x in leaves]

    @functools.lru_cache(maxsize=8)
    def _make_data(self, worlds: int):
        """Data with contact buffers for ``worlds`` worlds (concrete, also inside a trace; cached)."""
        with jax.ensure_compile_time_eval():
            return mjx.make_data(self.mj_model, impl="warp", naconmax=worlds * self.nconmax, njmax=self.njmax)

    def _shared_for(self, worlds: int) -> dict:
        """The shared buffers for ``worlds`` worlds, built in the trace (no large constants)."""
        impl = self._make_data(worlds)._impl
        out = {}
        for k in _shared_fields():
            v = getattr(impl, k)
            if isinstance(v, (jax.Array, np.ndarray)):
                v = np.asarray(v)
                fill = v.flat[0] if v.size else 0
                out[k] = jnp.full(v.shape, fill, v.dtype) if np.all(v == fill) else jnp.asarray(v)
            else:
                out[k] = v  # a static size (naconmax, nworld, ...)
        return out

    # -- the physics, on a batch of any shape -------------------------------
    def _run(self, fn, data, *per_world):
        """``fn(model, data, *per_world)`` for every world of a stripped batch (leading dims any)."""
        leaves = jax.tree.leaves(data)
        batch = leaves[0].shape[: leaves[0].ndim - self._world_ndim[0]]
        worlds = math.prod(batch)
        flat = [x.reshape((worlds,) + x.shape[len(batch):]) for x in leaves]
        full = jax.tree.unflatten(self._treedef, flat)
        full = full.replace(_impl=full._impl.replace(**self._shared_for(worlds)))
        extra = [x.reshape((worlds,) + x.shape[len(batch):]) for x in per_world]
        out = jax.vmap(lambda d, *a: strip(fn(self.model, d, *a)))(full, *extra)
        # Back in the one-world structure (its static sizes), so every call has the same output type.
        return jax.tree.unflatten(self._treedef, [x.reshape(batch + x.shape[1:]) for x in jax.tree.leaves(out)])

    def _batched(self, fn):
        """``_run(fn, ...)`` as one call however ``vmap`` nests around it: each vmap level's rule
        calls it again with that level's axis in front, so the innermost call sees the whole batch."""

        @jax.custom_batching.custom_vmap
        def call(data, *per_world):
            return self._run(fn, data, *per_world)

        @call.def_vmap
        def rule(axis_size, in_batched, data, *per_world):
            bcast = lambda x, b: x if b else jnp.broadcast_to(x, (axis_size,) + x.shape)  # noqa: E731
            args = jax.tree.map(bcast, (data, *per_world), tuple(in_batched))
            out = call(*args)
            return out, jax.tree.map(lambda _: True, out)

        return call

    @functools.cached_property
    def _forward(self):
        return self._batched(lambda m, d: mjx.forward(m, d))

    @functools.cached_property
    def _step(self):
        return self._batched(lambda m, d, u: mjx.step(m, d.replace(ctrl=u)))

    # -- brax's pipeline interface ------------------------------------------
    def init(self, sys, q, qd, act=None, ctrl=None, unused_debug=False) -> MjxState:
        """The brax MJX state at (q, qd), forward dynamics computed."""
        d = self.template.replace(qpos=q, qvel=qd)
        if act is not None:
            d = d.replace(act=act)
        if ctrl is not None:
            d = d.replace(ctrl=ctrl)
        return self._brax_state(self._forward(d))

    def step(self, sys, state: MjxState, act, unused_debug=False) -> MjxState:
        """One physics step with control ``act``."""
        fields = {f: getattr(state, f) for f in self._data_fields}
        d = self.template.replace(**fields)
        return self._brax_state(self._step(d, act))

    @functools.cached_property
    def _data_fields(self) -> tuple[str, ...]:
        return tuple(f.name for f in mjx.Data.fields())

    def _brax_state(self, d) -> MjxState:
        """brax's view of ``d``: q, qd and the links' world poses and motions (as brax's MJX pipeline)."""
        x = Transform(pos=d.xpos[1:], rot=d.xquat[1:])
        cvel = Motion(vel=d.cvel[1:, 3:], ang=d.cvel[1:, :3])
        offset = Transform.create(pos=d.xpos[1:] - d.subtree_com[self.body_rootid[1:]])
        xd = offset.vmap().do(cvel)
        fields = {f: getattr(d, f) for f in self._data_fields}
        return MjxState(q=d.qpos, qd=d.qvel, x=x, xd=xd, contact=None, **fields)
