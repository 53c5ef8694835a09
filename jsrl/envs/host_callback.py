"""Ordered host callbacks that a SafeEnv's ``reset``/``step`` call inside ``jit``, ``scan`` and ``vmap``.

``jax.experimental.io_callback(..., ordered=True)`` runs host code in program order, but JAX
refuses to ``vmap`` an ordered callback. :func:`host_call` gives it a vmap rule of its own:

* ``one_env`` (a host that holds ONE env's state: the Kinova arm, a wrapped Gymnasium env): a
  batch of one is the call itself, a larger batch is refused with ``refusal(batch size)``;
* batched (a host step that is a pure function of its arguments: the MuJoCo C tasks): the
  callback receives the whole batch (leading axes added by every enclosing vmap) and ``fn``
  runs once per element, in order, on the host.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import io_callback

__all__ = ["host_call", "one_env"]


def _with_batch(shapes, n: int):
    return jax.tree_util.tree_map(lambda s: jax.ShapeDtypeStruct((n,) + tuple(s.shape), s.dtype), shapes)


def _looped(fn):
    """``fn`` over the leading axis of every argument, its outputs stacked (host side)."""

    def run(*args):
        args = [np.asarray(a) for a in args]  # indexing a numpy array, not a device array, per element
        outs = [fn(*(a[i] for a in args)) for i in range(len(args[0]))]
        return jax.tree_util.tree_map(lambda *xs: np.stack(xs), *outs)

    return run


def host_call(fn: Callable, result_shapes, refusal: Callable[[int], str] | None = None) -> Callable:
    """``io_callback(fn, result_shapes, *args, ordered=True)`` with a vmap rule (module doc).

    ``refusal`` given: one env (a vmap over ``n > 1`` raises ``ValueError(refusal(n))``); None:
    batched, ``fn`` then runs once per batch element."""

    @jax.custom_batching.custom_vmap
    def call(*args):
        return io_callback(fn, result_shapes, *args, ordered=True)

    @call.def_vmap
    def _rule(axis_size, in_batched, *args):
        if refusal is not None:
            if axis_size != 1:
                raise ValueError(refusal(axis_size))
            out = call(*(x[0] if batched else x for x, batched in zip(args, in_batched)))
            return jax.tree_util.tree_map(lambda o: o[None], out), jax.tree_util.tree_map(lambda _: True, out)
        full = [x if batched else jnp.broadcast_to(x, (axis_size,) + jnp.shape(x)) for x, batched in
                zip(args, in_batched)]
        out = host_call(_looped(fn), _with_batch(result_shapes, axis_size))(*full)
        return out, jax.tree_util.tree_map(lambda _: True, out)

    return call


def one_env(fn: Callable, result_shapes, refusal: Callable[[int], str]) -> Callable:
    """:func:`host_call` for a host that holds one env's state: vmapped over more than one, refused."""
    return host_call(fn, result_shapes, refusal)
