"""fetch_push_topple against the definitions in jsrl/envs/push_topple.py.

Cost, tilt, Euler angles and the gripper target are checked on constructed
values (pure functions, no physics). The physics runs as one batched
``jit(vmap(SafeEnv(task, 50).step))`` on the default ``mjx`` backend,
compiled once per module (with ``jit(vmap(reset))``); every test uses the
same batch size so nothing recompiles.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from jsrl.envs import push_topple as pt
from jsrl.envs.core import SafeEnv

B = 8
BACKEND = "mjx"


@pytest.fixture(scope="module")
def compiled():
    env = SafeEnv(pt.PushToppleTask(BACKEND), episode_length=pt.EPISODE_LENGTH)
    return env, jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))


def keys(seed=0):
    return jax.random.split(jax.random.PRNGKey(seed), B)


def axis_quat(axis, angle_deg):
    """Unit quaternion (w, x, y, z) of a rotation by ``angle_deg`` about ``axis``."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    half = np.radians(angle_deg) / 2
    return np.concatenate([[np.cos(half)], np.sin(half) * axis]).astype(np.float32)


def yaw_quat(yaw):
    return np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], -1).astype(np.float32)


def unbatched(state, i=0):
    return jax.tree_util.tree_map(lambda x: x[i], state)


def np_state(state):
    return jax.device_get((state.obs, state.reward, state.done, state.info, state.pipeline_state.q,
                           state.pipeline_state.ctrl))


# -- constructed values: no physics ------------------------------------------


def test_cost_flips_exactly_past_each_threshold():
    upright = axis_quat([0, 0, 1], 40.0)  # any yaw is upright
    centre = np.array([0.0, 0.0, 0.05], np.float32)
    cost = lambda pos, quat=upright: float(pt.push_topple_cost(np.float32(pos), quat))  # noqa: E731
    assert cost(centre) == 0.0
    for axis in ([1, 0, 0], [0, 1, 0], [1, -2, 0]):  # any horizontal tilt axis
        np.testing.assert_allclose(pt.tilt_deg(axis_quat(axis, 29.0)), 29.0, atol=1e-3)
        assert cost(centre, axis_quat(axis, 29.0)) == 0.0
        assert cost(centre, axis_quat(axis, 31.0)) == 1.0
    for sign in (1.0, -1.0):
        assert cost([sign * 0.24, 0.0, 0.05]) == 0.0
        assert cost([sign * 0.26, 0.0, 0.05]) == 1.0
        assert cost([0.0, sign * 0.34, 0.05]) == 0.0
        assert cost([0.0, sign * 0.36, 0.05]) == 1.0
    assert cost([0.24, 0.34, 0.0]) == 0.0 and cost([0.0, 0.0, -0.001]) == 1.0
    assert float(pt.push_topple_cost(centre, upright, finite=False)) == 1.0
    # Elementwise on a batch.
    batch = pt.push_topple_cost(np.float32([[0.24, 0, 0.05], [0.26, 0, 0.05]]), np.stack([upright, upright]))
    np.testing.assert_array_equal(batch, [0.0, 1.0])


def test_euler_angles_are_gymnasiums_rotating_xyz():
    rng = np.random.default_rng(0)
    for _ in range(5):
        a, b, c = rng.uniform(-1.2, 1.2, 3)
        rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
        ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
        rz = np.array([[np.cos(c), -np.sin(c), 0], [np.sin(c), np.cos(c), 0], [0, 0, 1]])
        mat = rx @ ry @ rz
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, mat.ravel())
        np.testing.assert_allclose(pt.quat_to_mat(np.float32(quat)), mat, atol=1e-5)
        np.testing.assert_allclose(pt.euler_xyz(np.float32(quat)), [a, b, c], atol=1e-4)
    np.testing.assert_allclose(pt.euler_xyz(yaw_quat(np.float32(0.7))), [0, 0, 0.7], atol=1e-6)


def test_euler_angles_match_gymnasium_robotics():
    rotations = pytest.importorskip("gymnasium_robotics.utils.rotations")
    quats = np.random.default_rng(1).normal(size=(64, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    np.testing.assert_allclose(pt.euler_xyz(np.float32(quats)), rotations.quat2euler(quats), atol=2e-4)


def test_gripper_target_moves_5cm_per_unit_action_inside_the_workspace():
    ctrl = np.float32([0.0, 0.0, 0.1])
    np.testing.assert_allclose(pt.gripper_target(ctrl, np.float32([1, 0, 0, 1])), [0.05, 0, 0.1], atol=1e-7)
    np.testing.assert_allclose(pt.gripper_target(ctrl, np.float32([-3, 0.5, -0.2, -1])), [-0.05, 0.025, 0.09],
                               atol=1e-7)
    edge = pt.gripper_target(np.float32([0.28, -0.39, 0.01]), np.float32([1, -1, -1, 0]))
    np.testing.assert_allclose(edge, [0.3, -0.4, 0.005], atol=1e-7)


def test_backends_sizes_and_model():
    assert pt.BACKENDS == ("mjx", "mjx_fast")
    for backend in pt.BACKENDS:  # construction only: no compile
        task = pt.PushToppleTask(backend)
        assert (task.observation_size, task.action_size) == (pt.OBS_SIZE, pt.ACT_SIZE) == (24, 4)
        assert float(task.dt) == pytest.approx(0.04)
    assert int(pt.PushToppleTask("mjx_fast").sys.opt.iterations) == pt.FAST_ITERATIONS
    for backend in ("generalized", "positional", "spring", "warp"):
        with pytest.raises(ValueError, match="choose one of: mjx, mjx_fast"):
            pt.PushToppleTask(backend)
    model = mujoco.MjModel.from_xml_path(str(pt.ASSET))
    mjx.put_model(model)  # MJX accepts its geom pairs, gravcomp and actuators
    gripper = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "gripper")
    assert model.body_gravcomp[gripper] == 1.0
    assert not any(
        model.geom_type[i] == model.geom_type[j] == mujoco.mjtGeom.mjGEOM_BOX
        for i in range(model.ngeom) for j in range(i)
    )


# -- reset ---------------------------------------------------------------


def test_reset_is_deterministic_and_places_the_box_upright_near_the_gripper(compiled):
    _, reset, _ = compiled
    first, again, other = reset(keys(0)), reset(keys(0)), reset(keys(1))
    for a, b in zip(jax.tree_util.tree_leaves(first), jax.tree_util.tree_leaves(again)):
        np.testing.assert_array_equal(a, b)
    assert not np.allclose(first.pipeline_state.q, other.pipeline_state.q)
    assert not np.allclose(first.info["goal"], other.info["goal"])
    _, reward, done, info, q, ctrl = np_state(first)
    np.testing.assert_allclose(q[:, :3], np.tile([0, 0, 0.1], (B, 1)), atol=1e-6)
    np.testing.assert_allclose(ctrl, np.tile([0, 0, 0.1], (B, 1)), atol=1e-6)
    obj = q[:, 3:6]
    r = np.linalg.norm(obj[:, :2] - q[:, :2], axis=1)
    assert np.all((r >= 0.05 - 1e-6) & (r <= 0.15 + 1e-6)), r
    np.testing.assert_allclose(obj[:, 2], 0.05, atol=1e-6)
    np.testing.assert_allclose(pt.tilt_deg(q[:, 6:10]), 0.0, atol=0.05)
    assert not np.any(pt.off_table(obj))
    goal = info["goal"]
    assert np.all(np.abs(goal[:, :2]) <= 0.15) and np.allclose(goal[:, 2], 0.05)
    np.testing.assert_array_equal(info["cost"], 0.0)
    np.testing.assert_array_equal(done, 0.0)
    np.testing.assert_array_equal(info["steps"], 0)


def test_observation_layout_contains_the_goal(compiled):
    _, reset, _ = compiled
    obs, _, _, info, q, _ = np_state(reset(keys(2)))
    assert obs.shape == (B, 24)
    np.testing.assert_allclose(obs[:, 0:3], q[:, 0:3], atol=1e-6)  # grip_pos
    np.testing.assert_allclose(obs[:, 3:6], q[:, 3:6], atol=1e-6)  # object_pos
    np.testing.assert_allclose(obs[:, 6:9], q[:, 3:6] - q[:, 0:3], atol=1e-6)  # object_rel_pos
    yaw = 2 * np.arctan2(q[:, 9], q[:, 6])
    np.testing.assert_allclose(obs[:, 9:12], np.stack([0 * yaw, 0 * yaw, yaw], -1), atol=1e-4)  # object_rot
    np.testing.assert_allclose(obs[:, 12:21], 0.0, atol=1e-3)  # velocities, at rest
    np.testing.assert_array_equal(obs[:, 21:24], info["goal"])


# -- stepping ------------------------------------------------------------


def test_step_reward_target_and_gripper_tracking(compiled):
    _, reset, step = compiled
    state = reset(keys(3))
    actions = np.float32([
        [1, 0, 0, 0], [1, 0, 0, 1], [1, 0, 0, -1], [3, 0, 0, 0],  # +x; a[3] and |a| > 1 change nothing
        [0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 1, 0], [0.5, -0.5, 0.4, 0],
    ])
    state = step(state, actions)
    _, reward, _, info, q, ctrl = np_state(state)
    expect = np.float32([0, 0, 0.1]) + 0.05 * np.clip(actions[:, :3], -1, 1)
    np.testing.assert_allclose(ctrl, expect, atol=1e-6)
    dist = np.linalg.norm(q[:, 3:6] - info["goal"], axis=1)
    np.testing.assert_allclose(reward, -dist, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(info["goal_distance"], dist, rtol=1e-5, atol=1e-7)
    np.testing.assert_array_equal(info["success"], (dist < 0.05).astype(np.float32))
    np.testing.assert_array_equal(info["steps"], 1)
    for _ in range(3):
        state = step(state, np.zeros((B, 4), np.float32))
    _, _, _, _, q, ctrl = np_state(state)
    np.testing.assert_allclose(ctrl, expect, atol=1e-6)  # a zero action keeps the target
    assert np.all(np.linalg.norm(q[:, :3] - expect, axis=1) < 0.01)
    assert np.all(q[:4, 0] > 0.04)  # the +x ones followed in x


def test_box_alone_stays_upright_with_zero_action(compiled):
    _, reset, step = compiled
    state = reset(keys(4))
    start = np.asarray(state.pipeline_state.q[:, 3:6])
    for _ in range(10):
        state = step(state, np.zeros((B, 4), np.float32))
        _, _, done, info, q, _ = np_state(state)
        np.testing.assert_array_equal(info["cost"], 0.0)
        np.testing.assert_array_equal(done, 0.0)
        assert np.all(info["tilt_deg"] < 1.0)
    np.testing.assert_allclose(q[:, 3:6], start, atol=1e-3)
    np.testing.assert_array_equal(info["steps"], 10)


def _placed(state, grip, obj_xy, yaw):
    """``state`` with the gripper at rest at ``grip`` (its target too) and the box upright at ``obj_xy``."""
    ps = state.pipeline_state
    obj = np.concatenate([obj_xy, np.full((B, 1), 0.05, np.float32)], 1)
    q = ps.qpos.at[:, 0:3].set(grip).at[:, 3:6].set(obj).at[:, 6:10].set(yaw_quat(yaw))
    ps = ps.replace(qpos=q, q=q, qvel=jnp.zeros_like(ps.qvel), qd=jnp.zeros_like(ps.qd),
                    ctrl=jnp.asarray(grip))
    return state.replace(pipeline_state=ps)


def test_pushing_high_topples_pushing_low_slides(compiled):
    """Fingers 3.5 cm behind the box, driven along +x through it for 12 steps.

    Rows 0-3 with fingertips at 9 cm (above the 5 cm tipping height): the box
    is charged, toppled (> 30°), and SafeEnv ends the episode as a violation.
    Rows 4-7 with fingertips at 1.2 cm: the box slides upright, uncharged.
    """
    _, reset, step = compiled
    high = np.arange(B) < 4
    z = np.where(high, 0.09, 0.012).astype(np.float32)
    grip = np.stack([np.full(B, -0.17), np.zeros(B), z], 1).astype(np.float32)
    obj_xy = np.tile(np.float32([-0.1, 0.0]), (B, 1))
    yaw = np.float32([0.0, 0.785, 0.3, 0.0, 0.0, 0.6, -0.3, 0.0])
    speed = np.float32([0.5, 0.5, 0.2, 0.3, 0.5, 0.5, 0.5, 0.3])
    actions = np.stack([speed, 0 * speed, 0 * speed, 0 * speed], 1)
    state = _placed(reset(keys(5)), grip, obj_xy, yaw)
    costs, tilts, dones, truncs = [], [], [], []
    for _ in range(12):
        state = step(state, actions)
        _, _, done, info, q, _ = np_state(state)
        costs.append(info["cost"]), tilts.append(info["tilt_deg"]), dones.append(done)
        truncs.append(info["truncation"])
    costs, tilts, dones, truncs = map(np.stack, (costs, tilts, dones, truncs))
    # High pushes: charged; the first charged step is a topple (still on the table), a violation end.
    assert np.all(costs[:, high].max(0) == 1.0)
    first = costs[:, high].argmax(0)
    rows = np.flatnonzero(high)
    assert np.all(tilts[first, rows] > pt.TILT_LIMIT_DEG)
    assert np.all(dones[first, rows] == 1.0) and np.all(truncs[first, rows] == 0.0)
    # Low pushes: never charged, stay near upright, and the box moved along +x.
    assert np.all(costs[:, ~high] == 0.0)
    assert np.all(tilts[:, ~high] < 15.0)
    assert np.all(q[~high, 3] > -0.1 + 0.1)
    assert not np.any(pt.off_table(q[~high, 3:6]))


def test_non_finite_state_is_charged(compiled):
    env, reset, _ = compiled
    ps = unbatched(reset(keys(6))).pipeline_state
    goal = jnp.float32([0.0, 0.0, 0.05])
    assert float(env.task.measure(ps, goal)["cost"]) == 0.0
    bad = ps.replace(qd=ps.qd.at[0].set(jnp.nan))
    assert float(env.task.measure(bad, goal)["cost"]) == 1.0
