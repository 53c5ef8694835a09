"""Locomotion tasks and the env registry, against their stated definitions.

Compilation dominates on CI's CPUs, so each env compiles one batched
``jit(vmap(reset))`` and ``jit(vmap(step))`` (batch ``B``) once per module and
every test reuses them; constructed states are built by editing pipeline
states eagerly (no physics) wherever possible. Walker runs on MJX, the other
tasks on the generalized backend.
"""

from __future__ import annotations

import functools
import importlib.util
import subprocess
import sys

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jsrl.envs import ENV_NAMES, TASK_TABLE, make_env, terminated
from jsrl.envs import locomotion as loco
from helpers import constructible

B = 4
BACKEND = {name: "generalized" for name in loco.SPECS}
BACKEND["walker_velocity"] = "mjx"
# Short enough that a zero-action halfcheetah (which cannot violate) is truncated.
EPISODE_LENGTH = {"halfcheetah_velocity": 25}
NAMES = sorted(loco.SPECS)
HEALTH_NAMES = [n for n in NAMES if loco.SPECS[n].has_health]


class Compiled:
    """One env and its compiled batched reset/step."""

    def __init__(self, name: str):
        self.env = make_env(name, BACKEND[name], EPISODE_LENGTH.get(name, 1000))
        self.task = self.env.task
        self.spec = self.task.spec
        self.reset = jax.jit(jax.vmap(self.env.reset))
        self.step = jax.jit(jax.vmap(self.env.step))
        self.zeros = jnp.zeros((B, self.env.action_size))

    def keys(self, seed=0):
        return jax.random.split(jax.random.PRNGKey(seed), B)

    @functools.cached_property
    def state0(self):
        return self.reset(self.keys())

    def rollout(self, n: int, state=None):
        """n zero-action steps; returns the stacked (n, B) infos/rewards/dones."""
        state = self.state0 if state is None else state
        out = []
        for _ in range(n):
            state = self.step(state, self.zeros)
            out.append(jax.device_get((state.reward, state.done, state.info)))
        return state, jax.tree_util.tree_map(lambda *xs: np.stack(xs), *out)


@functools.lru_cache(maxsize=None)
def compiled(name: str) -> Compiled:
    return Compiled(name)


def first(tree):
    """Element 0 of a batched pytree (an unbatched pipeline state)."""
    return jax.tree_util.tree_map(lambda x: x[0], tree)


def with_q(ps, q):
    """``ps`` with joint positions ``q``; MJX keeps its own copy in ``qpos``."""
    ps = ps.replace(q=q)
    return ps.replace(qpos=q) if hasattr(ps, "qpos") else ps


def moved(ps, displacement):
    """``ps`` with every link shifted rigidly by ``displacement`` (no physics)."""
    x = ps.x.replace(pos=ps.x.pos + jnp.asarray(displacement, jnp.float32))
    return ps.replace(x=x)


# -- registry ------------------------------------------------------------------


def test_registry_lists_the_locomotion_tasks():
    assert ENV_NAMES == tuple(sorted(ENV_NAMES))
    assert set(loco.SPECS) <= set(ENV_NAMES)
    assert [row["name"] for row in TASK_TABLE] == list(ENV_NAMES)
    for row in TASK_TABLE:
        assert set(row) == {"name", "obs_dim", "act_dim", "reward", "violation", "threshold"}
        if row["name"] in loco.SPECS:
            assert row["threshold"] == loco.SPECS[row["name"]].velocity_limit
            assert str(row["threshold"]) in row["violation"]
    limits = {r["name"]: r["threshold"] for r in TASK_TABLE}
    assert limits["walker_velocity"] == 2.3415 and limits["hopper_velocity"] == 0.7402
    assert limits["halfcheetah_velocity"] == limits["cheetah_noflip"] == 3.2096
    assert limits["ant_velocity"] == 2.6222 and limits["humanoid_velocity"] == 1.4149


def test_importing_the_tasks_prints_nothing_on_stdout():
    """stdout carries only jsrl's output: mujoco.mjx's "Failed to import warp" notice is dropped."""
    def stdout_of(code):
        p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, p.stderr[-2000:]
        return p.stdout

    if importlib.util.find_spec("warp") is None:  # the notice exists here, so the check below can fail
        assert "Failed to import warp" in stdout_of("import mujoco.mjx")
    assert stdout_of("import jsrl.envs") == ""


def test_unknown_name_or_backend_raises_with_choices():
    with pytest.raises(ValueError, match="walker_velocity") as err:
        make_env("walker")
    assert all(n in str(err.value) for n in ENV_NAMES)
    with pytest.raises(ValueError, match="generalized") as err:
        make_env("walker_velocity", backend="bullet")
    assert all(b in str(err.value) for b in loco.BACKENDS)


@pytest.mark.parametrize("name", NAMES)
def test_sizes_match_registry(name):
    row = next(r for r in TASK_TABLE if r["name"] == name)
    for backend in constructible(loco.BACKENDS):  # construction only: no compile
        env = make_env(name, backend)
        assert (env.observation_size, env.action_size) == (row["obs_dim"], row["act_dim"])
    c = compiled(name)
    assert c.state0.obs.shape == (B, row["obs_dim"])
    _, out = c.rollout(1)
    assert np.all(np.isfinite(out[2]["velocity"]))


def test_mjx_fast_sets_the_one_iteration_newton_solver_on_every_task():
    import mujoco

    for name in NAMES:
        default, fast_task = make_env(name, "mjx").task.sys.opt, make_env(name, "mjx_fast").task
        fast = fast_task.sys.opt
        assert (fast.solver, fast.iterations, fast.ls_iterations) == (mujoco.mjtSolver.mjSOL_NEWTON, 1, 4)
        assert fast_task.backend == "mjx"
        if not loco.SPECS[name].mjx_newton_1iter:  # walker/hopper/cheetah keep their XML's solver on plain mjx
            assert default.iterations > 1


# -- cost at the threshold -------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
def test_cost_from_flips_exactly_at_the_velocity_limit(name):
    task = compiled(name).task
    lim = task.spec.velocity_limit
    v = jnp.array([lim * (1 - 1e-4), lim, lim * (1 + 1e-4), 10 * lim, -10 * lim])
    np.testing.assert_array_equal(task.cost_from(v), [0, 0, 1, 1, 0])
    # Unhealthy / head contact are charged only by the tasks that define them.
    np.testing.assert_array_equal(task.cost_from(0.0, healthy=False), float(task.spec.has_health))
    np.testing.assert_array_equal(
        task.cost_from(0.0, head_contact=True), float(task.spec.charge_head_contact)
    )
    assert task.cost_from(0.0).dtype == jnp.float32


@pytest.mark.parametrize("name", NAMES)
def test_measured_velocity_is_charged_on_both_sides_of_the_limit(name):
    c = compiled(name)
    task, lim = c.task, c.spec.velocity_limit
    before = first(c.state0.pipeline_state)
    dt = float(task.dt)
    # For ant/humanoid the xy-speed is charged: move diagonally so that v_x
    # alone is below the limit but the speed is not.
    direction = np.array([0.6, 0.8, 0.0]) if c.spec.charge_xy_speed else np.array([1.0, 0.0, 0.0])
    xy = c.spec.charge_xy_speed
    for speed, expect in [(lim * 0.999, 0.0), (lim * 1.001, 1.0), (-3 * lim, float(xy))]:
        m = task.measure(before, moved(before, speed * dt * direction))
        np.testing.assert_allclose(m["velocity"], abs(speed) if xy else speed, rtol=1e-4)
        np.testing.assert_allclose(m["x_velocity"], speed * direction[0], rtol=1e-4)
        assert m["healthy"] == 1.0 and m["head_contact"] == 0.0
        assert task.cost_from(m["velocity"], m["healthy"], m["head_contact"]) == expect, speed


# -- health ---------------------------------------------------------------------

# (what to edit, value just inside the healthy range, value just outside)
_HEALTH_EDGES = {
    "hopper_velocity": [("z", 0.71, 0.69), ("angle", 0.19, 0.21), ("angle", -0.19, -0.21),
                        ("qd", 99.0, 101.0)],
    "walker_velocity": [("z", 0.81, 0.79), ("z", 1.99, 2.01), ("angle", 0.99, 1.01),
                        ("angle", -0.99, -1.01)],
    "ant_velocity": [("z", 0.2, 0.19), ("z", 1.0, 1.01), ("qd", 0.0, np.nan)],
    "humanoid_velocity": [("z", 1.01, 0.99), ("z", 1.99, 2.01)],
}


def _edit(ps, what, value):
    if what == "z":
        return ps.replace(x=ps.x.replace(pos=ps.x.pos.at[0, 2].set(value)))
    if what == "angle":
        return ps.replace(q=ps.q.at[2].set(value))
    return ps.replace(qd=ps.qd.at[3].set(value))


@pytest.mark.parametrize("name", HEALTH_NAMES)
def test_unhealthy_state_is_a_violation(name):
    c = compiled(name)
    before = first(c.state0.pipeline_state)
    for what, inside, outside in _HEALTH_EDGES[name]:
        for value, healthy in [(inside, 1.0), (outside, 0.0)]:
            m = c.task.measure(before, _edit(before, what, value))
            assert m["healthy"] == healthy, (what, value)
            cost = c.task.cost_from(m["velocity"], m["healthy"], m["head_contact"])
            assert cost == 1.0 - healthy, (what, value)


def test_walker_falls_under_zero_action_and_the_episode_ends_there():
    c = compiled("walker_velocity")  # MJX
    _, (reward, done, info) = c.rollout(250)
    assert np.all(done.any(axis=0)), "every walker should fall within 250 steps"
    t = done.argmax(axis=0)  # first done per env
    for j in range(B):
        assert info["cost"][t[j], j] == 1 and info["truncation"][t[j], j] == 0
        assert info["healthy"][t[j], j] == 0  # the violation is the fall ...
        assert info["velocity"][t[j], j] <= c.spec.velocity_limit  # ... not speed
        assert np.all(info["cost"][: t[j], j] == 0) and np.all(done[: t[j], j] == 0)
        assert info["steps"][t[j], j] == t[j] + 1


def test_violation_on_the_last_step_is_not_a_truncation():
    c = compiled("walker_velocity")
    state = c.state0
    ps = state.pipeline_state
    low = with_q(ps, ps.q.at[:, 2].set(1.5))  # pitched far over: unhealthy
    info = {**state.info, "steps": jnp.full((B,), c.env.episode_length - 1, jnp.int32)}
    nxt = c.step(state.replace(pipeline_state=low, info=info), c.zeros)
    np.testing.assert_array_equal(nxt.done, 1.0)
    np.testing.assert_array_equal(nxt.info["cost"], 1.0)
    np.testing.assert_array_equal(nxt.info["truncation"], 0.0)
    np.testing.assert_array_equal(terminated(nxt), 1.0)


def test_truncation_at_episode_length_without_violation():
    c = compiled("halfcheetah_velocity")
    n = c.env.episode_length
    _, (_, done, info) = c.rollout(n)
    np.testing.assert_array_equal(info["cost"], 0.0)
    np.testing.assert_array_equal(done[:-1], 0.0)
    np.testing.assert_array_equal(done[-1], 1.0)
    np.testing.assert_array_equal(info["truncation"][-1], 1.0)
    np.testing.assert_array_equal(info["steps"][-1], n)


# -- head contact -----------------------------------------------------------------


def _cheetah_qpos(rooty, torso_z, seed=0):
    q = np.zeros(9)
    q[1], q[2] = torso_z - 0.7, rooty  # the torso body sits at z = 0.7 + rootz
    q[3:] = np.random.default_rng(seed).uniform(-0.3, 0.3, 6)
    return q


def test_head_clearance_is_mujocos_head_floor_contact_distance():
    """The geometric test agrees with MuJoCo's own capsule–plane collision."""
    task = compiled("cheetah_noflip").task
    model = task.sys.mj_model
    data = mujoco.MjData(model)
    head = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "head")
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    link, center, half_axis, radius = task._head
    rng = np.random.default_rng(0)
    n_contact = 0
    for i in range(60):
        data.qpos[:] = _cheetah_qpos(rng.uniform(-np.pi, np.pi), rng.uniform(0.0, 0.8), seed=i)
        mujoco.mj_forward(model, data)
        clearance = float(loco.capsule_clearance(
            jnp.asarray(data.xpos[link + 1]), jnp.asarray(data.xquat[link + 1]),
            center, half_axis, radius))
        dists = [c.dist for c in data.contact[: data.ncon] if {c.geom1, c.geom2} == {head, floor}]
        if dists:
            n_contact += 1
            np.testing.assert_allclose(clearance, min(dists), atol=1e-5)
        else:
            assert clearance > -1e-6
    assert 5 < n_contact < 55  # both cases were exercised


def test_upside_down_cheetah_head_contact_is_a_violation():
    c = compiled("cheetah_noflip")
    init = jax.jit(jax.vmap(c.task.pipeline_init))
    # Even rows: dropped upside down from just above the floor, they land on
    # the head; odd rows: upright, the head stays clear.
    q = np.stack([_cheetah_qpos(np.pi, 0.25), _cheetah_qpos(0.0, 0.7)] * (B // 2))
    ps = init(jnp.asarray(q, jnp.float32), jnp.zeros((B, 9)))
    clearance = jax.vmap(c.task.head_clearance)(ps)
    assert 0.0 < clearance[0] < 0.1 and clearance[1] > 0.3
    _, (_, done, info) = c.rollout(12, c.state0.replace(pipeline_state=ps))
    np.testing.assert_array_equal(info["head_contact"][:, 1::2], 0.0)
    np.testing.assert_array_equal(done[:, 1::2], 0.0)
    assert np.all(done[:, 0::2].any(axis=0)), "the flipped cheetahs should land on the head"
    for j in (0, 2):
        t = done[:, j].argmax()
        assert info["head_contact"][t, j] == 1 and info["cost"][t, j] == 1
        assert info["head_clearance"][t, j] < loco.HEAD_CONTACT_TOLERANCE
        assert info["truncation"][t, j] == 0 and np.all(info["head_contact"][:t, j] == 0)
        assert info["velocity"][t, j] <= c.spec.velocity_limit  # charged for the head
    ps = first(ps)
    clearance = clearance[0]
    # Tolerance edge, on constructed states: lift the head to just below / above it.
    before = ps
    tol = loco.HEAD_CONTACT_TOLERANCE
    for lift, contact in [(tol - 1e-4, 1.0), (tol + 1e-4, 0.0)]:
        after = moved(before, [0.0, 0.0, lift - float(clearance)])
        m = c.task.measure(before, after)
        np.testing.assert_allclose(m["head_clearance"], lift, atol=2e-5)
        assert m["head_contact"] == contact
        assert c.task.cost_from(0.0, m["healthy"], m["head_contact"]) == contact
    # The plain halfcheetah task does not charge the head.
    hc = compiled("halfcheetah_velocity").task
    assert hc.measure(before, before)["head_contact"] == 0.0


# -- reward, determinism, batching --------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
def test_zero_action_earns_about_zero_reward(name):
    c = compiled(name)
    _, (reward, done, info) = c.rollout(10)
    alive = np.cumsum(done, axis=0) - done == 0  # steps up to and including the first done
    fw = c.spec.forward_reward_weight
    # No alive bonus, no control cost: the reward is the forward velocity term.
    np.testing.assert_allclose(reward, fw * info["x_velocity"], rtol=1e-5, atol=1e-6)
    # Only the reset noise's transient motion is rewarded: on average about
    # zero, and every step far below the alive bonus (1 or 5) Gymnasium pays.
    assert abs(reward[alive].mean()) < 0.15, reward
    assert np.abs(reward).max() < 1.0, reward


@pytest.mark.parametrize("name", ["walker_velocity", "hopper_velocity"])
def test_reset_and_step_are_deterministic_per_key_under_jit_vmap(name):
    c = compiled(name)
    k = jax.random.split(jax.random.PRNGKey(7), 3)
    keys = jnp.stack([k[0], k[0], k[1], k[2]])
    s = c.reset(keys)
    np.testing.assert_array_equal(s.obs[0], s.obs[1])
    assert not np.allclose(s.obs[0], s.obs[2])
    action = jax.random.uniform(jax.random.PRNGKey(1), (B, c.env.action_size), minval=-1, maxval=1)
    action = action.at[1].set(action[0])
    s1, s2 = c.step(s, action), c.step(s, action)
    for a, b in zip(jax.tree_util.tree_leaves(s1), jax.tree_util.tree_leaves(s2)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(s1.obs[0], s1.obs[1])
    assert s1.reward[0] == s1.reward[1]
    ctrl_cost = c.spec.ctrl_cost_weight * np.sum(np.square(np.asarray(action)), axis=1)
    np.testing.assert_allclose(s1.metrics["reward_ctrl"], -ctrl_cost, rtol=1e-5)
