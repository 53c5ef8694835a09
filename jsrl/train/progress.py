"""Gross and net forward progress of an evaluation episode, from a task's progress coordinate.

A task may define ``progress(state) -> scalar`` (locomotion: the torso's x; point_hazard: minus
the distance to the goal). Over an episode x_0 … x_T, net = x_T − x_0 and gross = Σ_t |x_{t+1} − x_t|:
gross ≫ |net| is motion that cancels out (jittering in place), net < 0 is moving backward.
"""

from __future__ import annotations

import jax.numpy as jnp


def accumulate(net, gross, dx, alive):
    """Add one step's increment ``dx`` to (net, gross) where the episode is still ``alive``."""
    dx = jnp.where(alive > 0, dx, 0.0)
    return net + dx, gross + jnp.abs(dx)


def forward_progress(coords, alive):
    """(net, gross) of one trajectory: ``coords`` x_0 … x_T, ``alive`` (T,) 1 for the episode's steps."""
    dx = jnp.diff(coords)
    net, gross = accumulate(jnp.zeros(()), jnp.zeros(()), dx, alive)
    return jnp.sum(net), jnp.sum(gross)
