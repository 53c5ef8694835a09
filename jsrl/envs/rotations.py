"""Unit-quaternion helpers shared by the task modules (MuJoCo's convention: (w, x, y, z), body → world)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["quat_mul", "quat_rotate", "quat_to_mat"]


def quat_to_mat(quat: jax.Array) -> jax.Array:
    """Rotation matrix (..., 3, 3) of unit quaternion(s) (w, x, y, z), body → world."""
    w, x, y, z = (quat[..., i] for i in range(4))
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def quat_mul(a: jax.Array, b: jax.Array) -> jax.Array:
    """Hamilton product a ⊗ b (the rotation b, then a), elementwise over leading axes."""
    w1, x1, y1, z1 = (a[..., i] for i in range(4))
    w2, x2, y2, z2 = (b[..., i] for i in range(4))
    return jnp.stack([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ], axis=-1)


def quat_rotate(v: jax.Array, quat: jax.Array) -> jax.Array:
    """v rotated by unit quaternion(s) ``quat``."""
    return jnp.einsum("...ij,...j->...i", quat_to_mat(quat), v)
