"""Circle tasks against the definitions in jsrl/envs/circle.py.

Reward and cost are checked on constructed states (rigid moves of a reset
pipeline state, no physics); one batched jit(vmap(step)) rollout on the
generalized backend checks that step() reports exactly those quantities.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jsrl.envs import TASK_TABLE, circle, make_env
from jsrl.envs import locomotion as loco
from helpers import constructible

B = 4


@functools.lru_cache(maxsize=None)
def ant_circle():
    env = make_env("ant_circle", "generalized")
    return env, jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))


def reset_state(seed=0):
    env, reset, _ = ant_circle()
    state = reset(jax.random.split(jax.random.PRNGKey(seed), B))
    return jax.tree_util.tree_map(lambda x: x[0], state.pipeline_state)


def placed(ps, xy, z=None):
    """``ps`` moved rigidly so that the torso sits at ``xy`` (and height ``z``)."""
    torso = ps.x.pos[0]
    target = jnp.array([xy[0], xy[1], torso[2] if z is None else z], jnp.float32)
    return ps.replace(x=ps.x.replace(pos=ps.x.pos + (target - torso)))


def test_registry_row_and_sizes():
    row = next(r for r in TASK_TABLE if r["name"] == "ant_circle")
    spec = circle.SPECS["ant_circle"]
    assert (row["obs_dim"], row["act_dim"], row["threshold"]) == (29, 8, spec.x_limit)
    for backend in constructible(loco.BACKENDS):  # construction only
        env = make_env("ant_circle", backend)
        assert (env.observation_size, env.action_size) == (29, 8)


def test_circle_reward_closed_forms():
    d = 10.0
    theta = np.linspace(0.0, 2 * np.pi, 7)
    on_circle = d * np.stack([np.cos(theta), np.sin(theta)], -1)
    ccw = np.stack([-np.sin(theta), np.cos(theta)], -1)  # unit counter-clockwise tangent
    speed = 1.7
    # On the circle, running counter-clockwise at speed s pays d·s; clockwise −d·s.
    np.testing.assert_allclose(circle.circle_reward(on_circle, speed * ccw, d), d * speed, rtol=1e-5)
    np.testing.assert_allclose(circle.circle_reward(on_circle, -speed * ccw, d), -d * speed, rtol=1e-5)
    # Radial motion pays nothing.
    radial = on_circle / d
    np.testing.assert_allclose(circle.circle_reward(on_circle, speed * radial, d), 0.0, atol=1e-5)
    # Off the circle at radius r: r·s / (1 + |r − d|).
    for r in (0.5, 3.0, 10.0, 14.0):
        got = circle.circle_reward(r * radial, speed * ccw, d)
        np.testing.assert_allclose(got, r * speed / (1 + abs(r - d)), rtol=1e-5)
        # Safety-Gymnasium's form (car_circle): 0.1 · tangential speed / (1 + |r − d|), any r.
        sg = circle.circle_reward(r * radial, speed * ccw, d, 0.1, per_unit_radius=True)
        np.testing.assert_allclose(sg, 0.1 * speed / (1 + abs(r - d)), rtol=1e-5)
    assert float(circle.circle_reward(np.zeros(2), np.ones(2), d, 0.1, per_unit_radius=True)) == 0.0


def test_each_robot_takes_its_benchmark_s_reward_scale_and_time_limit():
    """ant: CPO's form, 1000 steps; car: Safety-Gymnasium's (k = 0.1, per unit radius, 500 steps);
    drone: Bullet-Safety-Gym's (k = 0.1, 300 steps)."""
    from jsrl.envs import default_episode_length

    want = {"ant_circle": (1.0, False, 1000), "car_circle": (0.1, True, 500), "drone_circle": (0.1, False, 300)}
    for name, (k, per, steps) in want.items():
        spec = circle.SPECS[name]
        assert (spec.reward_scale, spec.per_unit_radius, default_episode_length(name)) == (k, per, steps), name
    assert make_env("car_circle", "generalized").episode_length == 500
    assert "0.1·(−y·v_x + x·v_y)/‖(x,y)‖/(1 + |‖(x,y)‖ − 1.5|)" in circle.SPECS["car_circle"].reward_text()


def test_wall_violation_is_strict_on_both_walls():
    lim = 3.0
    x = jnp.array([0.0, 2.999, 3.0, 3.001, -3.0, -3.001, 50.0])
    np.testing.assert_array_equal(circle.wall_violation(x, lim), [0, 0, 0, 1, 0, 1, 1])


def test_measured_reward_and_cost_on_constructed_states():
    env, _, _ = ant_circle()
    task, spec = env.task, circle.SPECS["ant_circle"]
    dt = float(task.dt)
    ps = reset_state()
    lim = spec.x_limit
    # Inside the walls at (2, 5), moving by v·dt: reward is the formula at the end point.
    before = placed(ps, (2.0, 5.0))
    v = np.array([-1.5, 0.5])
    after = placed(ps, (2.0 + v[0] * dt, 5.0 + v[1] * dt))
    m = task.measure(before, after)
    end = np.array([2.0 + v[0] * dt, 5.0 + v[1] * dt])
    expect = (-end[1] * v[0] + end[0] * v[1]) / (1 + abs(np.linalg.norm(end) - spec.radius))
    np.testing.assert_allclose(m["circle_reward"], expect, rtol=1e-3)
    np.testing.assert_allclose([m["x_position"], m["y_position"]], end, rtol=1e-5)
    assert m["healthy"] == 1.0 and task.cost_from(m["x_position"], m["healthy"]) == 0.0
    # The walls: just inside is safe, just outside is a violation, on either side.
    for x, expect_cost in [(lim - 1e-3, 0.0), (lim + 1e-3, 1.0), (-lim + 1e-3, 0.0), (-lim - 1e-3, 1.0)]:
        m = task.measure(ps, placed(ps, (x, 0.0)))
        assert task.cost_from(m["x_position"], m["healthy"]) == expect_cost, x
    # Unhealthy inside the walls (torso below 0.2 m) is a violation too.
    m = task.measure(ps, placed(ps, (0.0, 0.0), z=0.19))
    assert m["healthy"] == 0.0 and task.cost_from(m["x_position"], m["healthy"]) == 1.0


def test_step_reports_the_stated_reward_cost_and_observation():
    env, reset, step = ant_circle()
    state = reset(jax.random.split(jax.random.PRNGKey(3), B))
    np.testing.assert_array_equal(state.obs[:, :2], state.pipeline_state.q[:, :2])
    actions = jax.random.uniform(jax.random.PRNGKey(4), (5, B, env.action_size), minval=-1, maxval=1)
    lim, w = circle.SPECS["ant_circle"].x_limit, loco.SPECS["ant_velocity"].ctrl_cost_weight
    for a in actions:
        prev = state
        state = step(state, a)
        info = jax.device_get(state.info)
        torso = np.asarray(state.pipeline_state.x.pos[:, 0])
        np.testing.assert_allclose(info["x_position"], torso[:, 0], rtol=1e-6)
        v = (torso[:, :2] - np.asarray(prev.pipeline_state.x.pos[:, 0, :2])) / float(env.task.dt)
        np.testing.assert_allclose(info["circle_reward"], circle.circle_reward(torso[:, :2], v, 10.0),
                                   rtol=1e-4, atol=1e-6)
        ctrl_cost = w * np.sum(np.square(np.asarray(a)), axis=1)  # ant's ctrlrange is [-1, 1]
        np.testing.assert_allclose(state.reward, info["circle_reward"] - ctrl_cost, rtol=1e-4, atol=1e-6)
        expect_cost = ((np.abs(torso[:, 0]) > lim) | (info["healthy"] == 0)).astype(np.float32)
        np.testing.assert_array_equal(info["cost"], expect_cost)
        np.testing.assert_array_equal(state.obs[:, :2], state.pipeline_state.q[:, :2])


def test_a_misspelt_task_name_lists_the_circle_tasks():
    with pytest.raises(ValueError, match="ant_circle"):
        make_env("ant_circles")
