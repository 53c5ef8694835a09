"""Checkpoints of the full (all-runs) train state with orbax, for exact resume.

A checkpoint holds every leaf of the batched :class:`TrainState` (agent,
envs, replay buffers, RNG keys) plus a small JSON record (the chunk index it
was taken after, env steps, a config fingerprint). Orbax writes each step to a
temporary directory and renames it when complete, so a crash mid-write leaves
the previous checkpoint intact and loadable.

Leaves are stored as a flat list and restored into the tree structure of a
freshly built state, so any registered pytree (Flax structs, Brax states)
round-trips without orbax needing to know its classes. The meta also lists the
hyperparameter leaves the state holds (``hparam_keys``), so a later jsrl whose algorithm has
more of them can restore it (:mod:`jsrl.train.hparam_migration`).
"""

from __future__ import annotations

import os

import jax
import numpy as np
import orbax.checkpoint as ocp


class CheckpointError(RuntimeError):
    pass


def _manager(directory: str, max_to_keep: int = 2, create: bool = True) -> ocp.CheckpointManager:
    options = ocp.CheckpointManagerOptions(
        max_to_keep=max_to_keep, create=create, enable_async_checkpointing=False
    )
    return ocp.CheckpointManager(os.path.abspath(directory), options=options, item_names=("state", "meta"))


class Checkpointer:
    def __init__(self, directory: str, max_to_keep: int = 2):
        self.directory = directory
        self._mngr = _manager(directory, max_to_keep)

    def save(self, step: int, state, meta: dict) -> None:
        # Orbax refuses zero-size arrays (MJX states hold some, e.g. empty contact
        # sets); they carry no data, so they are skipped and rebuilt from the template.
        # jax.Arrays go to orbax as they are: with several processes each writes its own shards
        # (np.asarray cannot read another host's).
        leaves = {f"{i:05d}": x if isinstance(x, jax.Array) else np.asarray(x)
                  for i, x in enumerate(jax.tree_util.tree_leaves(state)) if np.size(x) > 0}
        self._mngr.save(
            step,
            args=ocp.args.Composite(state=ocp.args.StandardSave(leaves), meta=ocp.args.JsonSave(meta)),
            force=True,
        )
        self._mngr.wait_until_finished()

    def close(self) -> None:
        self._mngr.close()


def latest_step(directory: str) -> int | None:
    if not os.path.isdir(directory):
        return None
    mngr = _manager(directory, create=False)
    try:
        return mngr.latest_step()
    finally:
        mngr.close()


def _host_sharding():
    """Where a restored state is read to: host memory (the CPU device), or, when JAX was started
    without a CPU backend (JAX_PLATFORMS=cuda), the first local device."""
    try:
        device = jax.local_devices(backend="cpu")[0]
    except RuntimeError:
        device = jax.local_devices()[0]
    return jax.sharding.SingleDeviceSharding(device)


def _open(directory: str) -> ocp.CheckpointManager:
    if not os.path.isdir(directory):
        raise CheckpointError(f"no checkpoint directory at {directory}")
    return _manager(directory, create=False)


def _read_meta(mngr, directory: str, step: int | None) -> tuple[int, dict]:
    step = mngr.latest_step() if step is None else step
    if step is None:
        raise CheckpointError(f"no complete checkpoint in {directory}")
    try:
        return step, dict(mngr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"])
    except Exception as e:  # orbax raises many types for damaged files
        raise CheckpointError(f"checkpoint {step} in {directory} is unreadable: {type(e).__name__}: {e}") from None


def read_meta(directory: str, step: int | None = None) -> tuple[int, dict]:
    """``(step, meta)`` of the latest (or the given) checkpoint, without reading its arrays."""
    mngr = _open(directory)
    try:
        return _read_meta(mngr, directory, step)
    finally:
        mngr.close()


def restore(directory: str, template, step: int | None = None):
    """Restore ``(state, meta)``; ``template`` is a state (or its ``eval_shape``) of the same
    structure whose leaves have the run axis first, one row per real run.

    A checkpoint holds the state as it was on the devices, padding rows included (meta
    ``padded_runs``; slicing them off first would gather every leaf onto every device); the
    first ``len(runs)`` rows are the real runs. Older checkpoints without ``padded_runs`` hold
    exactly the real runs. Every process reads the whole state into host memory (the runner
    pads it there for its own device count and places each run's rows where they belong).
    """
    mngr = _open(directory)
    try:
        step, meta = _read_meta(mngr, directory, step)
        rows = meta.get("padded_runs")
        leaves_t, treedef = jax.tree_util.tree_flatten(template)
        host = _host_sharding()
        shape = lambda t: (int(rows), *t.shape[1:]) if rows else tuple(t.shape)  # noqa: E731
        abstract = {f"{i:05d}": jax.ShapeDtypeStruct(shape(x), x.dtype, sharding=host) for i, x in enumerate(leaves_t)
                    if np.prod(x.shape) > 0}
        try:
            out = mngr.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract)))
        except Exception as e:
            raise CheckpointError(f"checkpoint {step} in {directory} is unreadable: {type(e).__name__}: {e}") from None
        stored = out["state"]
        if len(stored) != len(abstract):
            raise CheckpointError(f"checkpoint {step} has {len(stored)} arrays, expected {len(abstract)}")
        leaves = []
        for i, t in enumerate(leaves_t):
            if np.prod(t.shape) == 0:
                leaves.append(np.zeros(t.shape, t.dtype))
                continue
            x = np.asarray(stored[f"{i:05d}"])
            if x.shape != shape(t):
                raise CheckpointError(f"checkpoint array {i} has shape {x.shape}, expected {shape(t)}")
            leaves.append(x[: t.shape[0]])
        return jax.tree_util.tree_unflatten(treedef, leaves), meta, step
    finally:
        mngr.close()


def listed_steps(directory: str) -> list[int]:
    """The step directories on disk, without orbax (whose manager synchronises all processes,
    so one process alone must not build one); a step being written has a temporary name."""
    if not os.path.isdir(directory):
        return []
    return sorted(int(n) for n in os.listdir(directory) if n.isdigit())
