"""Checkpoints round-trip every leaf of a train state, MJX physics state included."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jsrl.envs import make_env
from jsrl.train import checkpoint


def test_roundtrip_with_zero_size_leaves_and_mjx_state(tmp_path):
    env = make_env("walker_velocity", backend="mjx")
    physics = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), 2))
    state = {"physics": physics, "empty": jnp.zeros((2, 0, 3)), "count": jnp.arange(3, dtype=jnp.int32)}
    assert any(np.size(x) == 0 for x in jax.tree_util.tree_leaves(state))
    ck = checkpoint.Checkpointer(str(tmp_path / "ck"))
    ck.save(10, state, {"chunk": 1})
    ck.close()
    restored, meta, step = checkpoint.restore(str(tmp_path / "ck"), jax.eval_shape(lambda: state))
    assert step == 10 and meta == {"chunk": 1}
    for a, b in zip(jax.tree_util.tree_leaves(state), jax.tree_util.tree_leaves(restored)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        assert np.asarray(a).dtype == np.asarray(b).dtype


def test_wrong_template_is_a_clear_error(tmp_path):
    ck = checkpoint.Checkpointer(str(tmp_path / "ck"))
    ck.save(1, {"a": jnp.ones((3,))}, {"chunk": 1})
    ck.close()
    with pytest.raises(checkpoint.CheckpointError):
        checkpoint.restore(str(tmp_path / "ck"), {"a": jax.ShapeDtypeStruct((4,), jnp.float32)})
    with pytest.raises(checkpoint.CheckpointError, match="no checkpoint directory"):
        checkpoint.restore(str(tmp_path / "missing"), {"a": jnp.ones(3)})
