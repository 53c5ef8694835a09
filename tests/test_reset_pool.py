"""``LoopConfig.reset_pool``: finished envs restart from resets drawn at each chunk's start.

It changes how initial states are drawn (a pool of fresh draws per chunk, used in turn and
reused only once all are used), never anything else; with ``branchless`` it removes the reset branch at the cost
of a gather. Shared tiny run: point_hazard, 2 envs, episodes of 7 steps (many resets).
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jsrl.agents.base import Spec
from jsrl.agents.sac import NetConfig
from jsrl.agents.sac_lag import make_sac_lag
from jsrl.envs import make_env
from jsrl.train.loop import LoopConfig, make_group_train, make_train

POOL = 40  # more than a chunk's restarts here (2 envs x 100 steps / 7)
BASE = LoopConfig(total_steps=300, num_envs=2, warmup_steps=61, buffer_size=400, chunk_steps=100,
                  safety_buffer_size=100, initial_buffer_size=400, initial_fill=2, eval_episodes=1,
                  reset_pool=POOL)


def _env_agent():
    env = make_env("point_hazard", episode_length=7)
    agent = make_sac_lag(NetConfig(hidden=(8,), batch_size=8), Spec(env.observation_size, env.action_size))
    return env, agent


def _run(cfg, chunks=None):
    """Per chunk: (state after it, its metrics, the pool it drew, D_0 rows it added)."""
    env, agent = _env_agent()
    trainer = make_train(env, agent, cfg)
    hp = {k: jnp.asarray(v, jnp.float32) for k, v in agent.hparams.items()}
    state = trainer.init(jax.random.PRNGKey(3), hp)
    chunk = jax.jit(trainer.chunk)
    out = []
    for c in range(chunks or cfg.num_chunks):
        before = int(state.buffers.initial.size)
        state, m = chunk(state, c * cfg.chunk_iters)
        added = np.asarray(state.buffers.initial.data)[before:int(state.buffers.initial.size)]
        out.append((state, m, np.asarray(state.reset_pool.obs), added))
    return out


@pytest.fixture(scope="module")
def pooled():
    return _run(BASE)


def test_every_episode_restarts_from_its_chunk_s_pool(pooled):
    for _, m, pool, added in pooled:
        assert pool.shape[0] == POOL and len(np.unique(pool.round(6), axis=0)) == POOL  # distinct draws
        assert float(m["episodes"]) > 10 and len(added) == float(m["episodes"])  # one D_0 row per reset
        # restart k of the chunk (in iteration, then env order) starts from the pool's k-th draw
        np.testing.assert_array_equal(added, pool[:len(added)])


def test_a_pool_is_reused_in_turn_only_once_all_of_it_was_used():
    (_, m, pool, added), = _run(dataclasses.replace(BASE, reset_pool=5), chunks=1)
    assert len(added) > 10
    np.testing.assert_array_equal(added, pool[np.arange(len(added)) % 5])


def test_each_chunk_draws_a_new_pool(pooled):
    pools = [p for _, _, p, _ in pooled]
    assert not np.allclose(pools[0], pools[1]) and not np.allclose(pools[1], pools[2])


def test_a_branchless_pool_gives_the_same_run(pooled):
    """With the pool, ``branchless`` selects a gather instead of branching: nothing else changes."""
    other = _run(dataclasses.replace(BASE, branchless=True))
    for (s0, m0, p0, a0), (s1, m1, p1, a1) in zip(pooled, other):
        np.testing.assert_array_equal(p0, p1)
        np.testing.assert_array_equal(a0, a1)
        for a, b in zip(jax.tree_util.tree_leaves(s0.agent), jax.tree_util.tree_leaves(s1.agent)):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
        for k in ("episode_return", "violations", "updates", "critic_loss"):
            np.testing.assert_allclose(m0[k], m1[k], rtol=1e-5, atol=1e-6)


def test_without_a_pool_the_state_has_none_and_resets_are_fresh():
    env, agent = _env_agent()
    trainer = make_train(env, agent, dataclasses.replace(BASE, reset_pool=0))
    hp = {k: jnp.asarray(v, jnp.float32) for k, v in agent.hparams.items()}
    state = trainer.init(jax.random.PRNGKey(3), hp)
    assert state.reset_pool is None
    state, m = jax.jit(trainer.chunk)(state, 0)
    added = np.asarray(state.buffers.initial.data)[BASE.initial_fill + BASE.num_envs:int(state.buffers.initial.size)]
    assert len(added) > 10 and len(np.unique(added.round(6), axis=0)) == len(added)  # no repeats


def test_a_group_draws_each_member_s_pool():
    env, agent = _env_agent()
    group = make_group_train(env, (agent, agent), BASE)
    hp = {k: jnp.full((2,), v, jnp.float32) for k, v in agent.hparams.items()}
    states = tuple(jax.vmap(m.init)(jax.random.split(jax.random.PRNGKey(i), 2), hp) for i, m in enumerate(group.members))
    states, _ = jax.jit(group.blocks.start)(states)  # a chunk's start draws the pools (no update compiled)
    pools = [np.asarray(s.reset_pool.obs) for s in states]
    assert pools[0].shape == (2, POOL, env.observation_size)
    assert not np.allclose(pools[0], pools[1]) and not np.allclose(pools[0][0], pools[0][1])


def test_a_negative_pool_is_refused():
    with pytest.raises(ValueError, match="reset_pool must be >= 0"):
        LoopConfig(reset_pool=-1).validate()


def test_a_physical_env_refuses_a_pool():
    env, agent = _env_agent()
    env.task.physical = True
    with pytest.raises(ValueError, match="cannot be drawn ahead"):
        make_train(env, agent, BASE)
