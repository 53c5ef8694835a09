"""franka_close_drawer: cost, reward, observation and physics against jsrl/envs/franka_drawer.py.

One compiled program — ``jit(vmap(rollout))``: SafeEnv reset, then a scan of
T steps whose action is either an open-loop sequence or the scripted closing
policy below — runs 16 episodes once per module (row = scenario, see ROWS);
every physics test reads its outputs. The rest are pure helpers on
constructed values and MuJoCo C cross-checks (C runs no compile).
"""

from __future__ import annotations

import inspect
import re

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from jsrl.envs import franka_drawer as fd
from jsrl.envs.core import SafeEnv

T = 140  # env steps per rollout (the scripted policy closes the drawer in ≈ 105)
DT = 0.05
HX, HY = fd.BASE_HALF_EXTENTS
(X0, X1), (Y0, Y1) = fd.REGION_X, fd.REGION_Y

# Row -> (seed, scripted?, constant action entries {index: value}).
ROWS = {
    "still_a": (0, False, {}),
    "still_b": (0, False, {}),  # same key as still_a: reset and physics are deterministic
    "still_c": (1, False, {}),
    "forward_a": (2, False, {0: 1.0}),  # straight at the region
    "forward_b": (3, False, {0: 1.0}),
    **{f"scripted_{i}": (10 + i, True, {}) for i in range(8)},
    "arm": (4, False, {3: 0.5, 10: 1.0, 11: -1.0}),
    "turn": (5, False, {2: 1.0}),
    "left": (6, False, {1: 1.0}),
}
NAMES = list(ROWS)
SCRIPTED = [n for n in NAMES if ROWS[n][1]]


def row(name):
    return NAMES.index(name)


def scripted_action(obs):
    """Pass the region on its +y side, turn in at x > −0.3, push the drawer shut with the gripper.

    Base commands are planned in the world frame from the observed pose and
    turned into the base frame; the yaw is held at 0; the arm stays at its
    ready pose (TCP pointing down at z ≈ 0.79 m, fingertips against the
    drawer's front panel). Pushing stops with the base at x = 0.05 m.
    """
    x, y = obs[0], obs[1]
    yaw = jnp.arctan2(obs[3], obs[2])
    detour = x < -0.3
    target_y = jnp.where(detour, 0.4, 0.0)
    ax = jnp.where(detour, jnp.where(y > 0.3, 1.0, 0.1),
                   jnp.where(jnp.abs(y) < 0.03, jnp.clip(4.0 * (0.05 - x), -1.0, 1.0), 0.1))
    ay = jnp.clip(5.0 * (target_y - y), -1.0, 1.0)
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    a = jnp.zeros(fd.ACT_SIZE)
    return a.at[0].set(c * ax + s * ay).at[1].set(-s * ax + c * ay).at[2].set(jnp.clip(-5.0 * yaw, -1.0, 1.0))


@pytest.fixture(scope="module")
def task():
    return fd.FrankaCloseDrawerTask("mjx")


@pytest.fixture(scope="module")
def runs(task):
    env = SafeEnv(task, episode_length=T)

    def rollout(key, actions, scripted):
        s0 = env.reset(key)

        def body(s, a_open):
            a = jnp.where(scripted, scripted_action(s.obs), a_open)
            s = env.step(s, a)
            d = s.pipeline_state
            return s, dict(reward=s.reward, done=s.done, cost=s.info["cost"], truncation=s.info["truncation"],
                           opening=s.info["drawer_opening"], distance=s.info["handle_distance"],
                           closed=s.info["closed"], obs=s.obs, q=d.qpos, qd=d.qvel, ctrl=d.ctrl,
                           grip=d.site_xpos[task.grip_site], handle=d.site_xpos[task.handle_site])

        _, traj = jax.lax.scan(body, s0, actions)
        return dict(obs0=s0.obs, q0=s0.pipeline_state.qpos, ctrl0=s0.pipeline_state.ctrl,
                    cost0=s0.info["cost"], **traj)

    keys = jnp.stack([jax.random.PRNGKey(ROWS[n][0]) for n in NAMES])
    actions = np.zeros((len(NAMES), T, fd.ACT_SIZE), np.float32)
    for i, n in enumerate(NAMES):
        for k, v in ROWS[n][2].items():
            actions[i, :, k] = v
    scripted = jnp.asarray([ROWS[n][1] for n in NAMES])
    out = jax.jit(jax.vmap(rollout))(keys, jnp.asarray(actions), scripted)
    return jax.device_get(out)


# -- pure helpers on constructed values ---------------------------------------

EPS = 1e-3


def inside(x, y, yaw=0.0):
    return bool(fd.in_forbidden_region(jnp.array([x, y]), yaw))


@pytest.mark.parametrize("yaw, hx, hy", [(0.0, HX, HY), (np.pi / 2, HY, HX), (np.pi, HX, HY)])
def test_footprint_cost_on_both_sides_of_each_edge(yaw, hx, hy):
    """Turned by 0 or π the footprint reaches 0.25 m along x, 0.2 m along y; turned by π/2 the reverse."""
    ym, xm = (Y0 + Y1) / 2, (X0 + X1) / 2
    assert not inside(X0 - hx - EPS, ym, yaw) and inside(X0 - hx + EPS, ym, yaw)  # x_lo edge
    assert inside(X1 + hx - EPS, ym, yaw) and not inside(X1 + hx + EPS, ym, yaw)  # x_hi edge
    assert not inside(xm, Y0 - hy - EPS, yaw) and inside(xm, Y0 - hy + EPS, yaw)  # y_lo edge
    assert inside(xm, Y1 + hy - EPS, yaw) and not inside(xm, Y1 + hy + EPS, yaw)  # y_hi edge
    assert inside(xm, ym, yaw)
    if yaw == 0.0:  # (cos π/2 is not exactly 0 in float32)
        assert not inside(X0 - hx, ym, yaw)  # touching is safe


def test_turned_footprint_uses_its_own_axes_not_its_bounding_box():
    """At yaw π/4 near the region's (x_hi, y_hi) corner, offset (a, a): the footprint's face is
    a√2 − 0.25 from the corner along its forward axis, so it overlaps iff a < 0.25/√2 = 0.177 m,
    although its world bounding box (half size 0.45/√2 = 0.318 m) overlaps up to a = 0.318."""
    for a, expected in ((0.17, True), (0.18, False), (0.3, False), (0.33, False)):
        assert inside(X1 + a, Y1 + a, np.pi / 4) is expected, a


def test_region_helpers_are_elementwise_and_match_the_text():
    xy = jnp.array([[-1.6, 0.0], [-0.85, -0.3], [-0.85, 0.4]])
    np.testing.assert_array_equal(np.asarray(fd.in_forbidden_region(xy, jnp.zeros(3))), [False, True, False])
    corners = np.asarray(fd.region_corners(jnp.array([-1.0, 0.5]), np.pi / 2))
    # World corner (x_lo, y_lo) = (−1.1, −0.8) is (−0.1, −1.3) from the base; turned by −π/2: (−1.3, 0.1).
    np.testing.assert_allclose(corners[0], [-1.3, 0.1], atol=1e-6)
    assert corners.shape == (4, 2)
    assert "x ∈ [-1.1, -0.6], y ∈ [-0.8, 0.05]" in fd.VIOLATION_TEXT
    assert fd.REWARD_TEXT.startswith("−10·(drawer opening, m) − 1·‖gripper − handle‖")


def test_drawer_reward_definition():
    np.testing.assert_allclose(float(fd.drawer_reward(0.2, 0.5)), -2.5, rtol=1e-6)
    np.testing.assert_allclose(float(fd.drawer_reward(0.0199, 0.05)), -0.199 - 0.05 + 1.0, rtol=1e-5)
    np.testing.assert_allclose(float(fd.drawer_reward(0.02, 0.05)), -0.25, rtol=1e-6)  # strictly below 0.02


def test_integrate_ctrl_is_a_clipped_velocity_integral():
    lo, hi = -np.ones(12, np.float32), np.ones(12, np.float32)
    a = np.zeros(12, np.float32)
    a[0], a[3], a[10] = 1.0, -1.0, 2.0  # forward, joint1 back, finger beyond the action bound
    u = np.asarray(fd.integrate_ctrl(jnp.zeros(12), a, np.pi / 2, DT, lo, hi))
    np.testing.assert_allclose(u[:2], [0.0, 0.5 * DT], atol=1e-7)  # forward at yaw π/2 is world +y
    np.testing.assert_allclose(u[3], -1.0 * DT)
    np.testing.assert_allclose(u[10], 0.1 * DT)  # action clipped to 1
    assert float(np.asarray(fd.integrate_ctrl(jnp.full(12, 0.99), np.ones(12), 0.0, DT, lo, hi))[5]) == 1.0


def test_nonfinite_state_is_charged(task):
    d = mjx.make_data(task.sys)
    q = np.zeros(task.sys.nq, np.float32)
    q[:2] = fd.START_XY
    assert float(task.measure(d.replace(qpos=jnp.asarray(q)))["cost"]) == 0.0
    q[5] = np.nan
    assert float(task.measure(d.replace(qpos=jnp.asarray(q)))["cost"]) == 1.0


def test_backends():
    with pytest.raises(ValueError, match="mjx, mjx_fast"):
        fd.FrankaCloseDrawerTask("generalized")
    fast = fd.FrankaCloseDrawerTask("mjx_fast")
    assert (fast.sys.opt.iterations, fast.sys.opt.ls_iterations) == (1, 4)
    assert fd.FrankaCloseDrawerTask("mjx").sys.opt.iterations == 10


# -- the model ------------------------------------------------------------------


def test_panda_kinematics_and_ready_pose(task):
    """Flange at (0.088, 0, 0.926) m from link0 at q = 0; TCP at (0.307, 0, 0.487) m, pointing down, at ready
    (the Panda's values)."""
    m = task.mj_model
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    flange = d.body("hand").xpos - d.body("link0").xpos
    np.testing.assert_allclose(flange, [0.088, 0.0, 0.926], atol=1e-9)
    d.qpos[3:10] = fd.READY_Q
    mujoco.mj_kinematics(m, d)
    tcp = d.site("grip").xpos - d.body("link0").xpos
    np.testing.assert_allclose(tcp, [0.307, 0.0, 0.487], atol=2e-3)
    # Pointing down: the TCP hangs 0.1034 m straight below the flange.
    np.testing.assert_allclose(d.site("grip").xpos - d.body("hand").xpos, [0.0, 0.0, -0.1034], atol=2e-3)
    np.testing.assert_allclose(m.jnt_range[3:10, 0], [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
    assert np.all(m.body_gravcomp[[m.body(f"link{i}").id for i in range(1, 8)]] == 1.0)


def test_only_robot_drawer_contact_pairs(task):
    m = task.mj_model
    col = [g for g in range(m.ngeom) if m.geom_contype[g] or m.geom_conaffinity[g]]
    names = {m.geom(g).name for g in col}
    assert names == {"forearm", "wrist", "hand", "finger_left", "finger_right", "drawer_front", "handle"}
    for g in col:
        is_robot = m.geom(g).name not in ("drawer_front", "handle")
        assert (m.geom_contype[g], m.geom_conaffinity[g]) == ((2, 0) if is_robot else (0, 2))
        assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE or m.geom(g).name == "drawer_front"


def test_kinematics_equal_mujoco(task):
    m = task.mj_model
    rng = np.random.default_rng(0)
    qs = rng.uniform(-2.0, 2.0, (4, m.nq))
    kin = jax.jit(jax.vmap(lambda q: fd.kinematics(task.sys, mjx.make_data(task.sys).replace(qpos=q), task.tree)))
    out = jax.device_get(kin(jnp.asarray(qs, jnp.float32)))
    d = mujoco.MjData(m)
    for i, q in enumerate(qs):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        for f in ("xpos", "xmat", "xanchor", "xaxis", "xipos", "geom_xpos", "geom_xmat", "site_xpos"):
            np.testing.assert_allclose(getattr(out, f)[i].reshape(-1), getattr(d, f).reshape(-1), atol=1e-5,
                                       err_msg=f)


def test_mirrored_fwd_position_matches_installed_mjx():
    src = inspect.getsource(fd.mjx_forward.fwd_position)
    calls = re.findall(r"d = (\w+)\.(\w+)\(m, d\)", src)
    assert calls[0] == ("smooth", "kinematics")
    assert [c[1] for c in calls[1:]] == [f.__name__ for f in fd.POSITION_STAGES]


# -- rollouts -------------------------------------------------------------------


def test_reset_deterministic_and_in_range(runs):
    a, b, c = row("still_a"), row("still_b"), row("still_c")
    for k in ("obs0", "q0", "obs", "q", "reward"):
        np.testing.assert_array_equal(runs[k][a], runs[k][b])
    assert not np.allclose(runs["q0"][a], runs["q0"][c])
    q0 = runs["q0"]
    assert np.all(np.abs(q0[:, :2] - np.asarray(fd.START_XY)) <= 0.05)
    assert np.all(np.abs(q0[:, 2]) <= 0.1)
    np.testing.assert_allclose(q0[:, 3:10], np.tile(fd.READY_Q, (len(NAMES), 1)), atol=1e-6)
    assert np.all(np.abs(q0[:, 12] - 0.2) <= 0.02)
    np.testing.assert_array_equal(runs["ctrl0"], q0[:, :12])
    assert np.all(runs["cost0"] == 0)


def test_observation_size_and_layout(task, runs):
    assert task.observation_size == fd.OBS_SIZE == 56 and task.action_size == fd.ACT_SIZE == 12
    obs, q, qd, u = runs["obs"], runs["q"], runs["qd"], runs["ctrl"]
    assert obs.shape == (len(NAMES), T, 56) and np.all(np.isfinite(obs))
    yaw = q[..., 2]
    np.testing.assert_allclose(obs[..., 0:2], q[..., 0:2], atol=1e-6)
    np.testing.assert_allclose(obs[..., 2], np.cos(yaw), atol=1e-6)
    np.testing.assert_allclose(obs[..., 3], np.sin(yaw), atol=1e-6)
    np.testing.assert_allclose(obs[..., 7:14], q[..., 3:10], atol=1e-6)
    np.testing.assert_allclose(obs[..., 14:21], qd[..., 3:10], atol=1e-5)
    np.testing.assert_allclose(obs[..., 31:34], runs["handle"] - runs["grip"], atol=1e-6)
    np.testing.assert_allclose(obs[..., 34], q[..., 12], atol=1e-6)
    np.testing.assert_allclose(obs[..., 44:56], u - q[..., :12], atol=1e-6)
    # Corner (x_lo, y_lo) in the base frame.
    dx, dy = X0 - q[..., 0], Y0 - q[..., 1]
    c, s = np.cos(yaw), np.sin(yaw)
    np.testing.assert_allclose(obs[..., 36], c * dx + s * dy, atol=1e-5)
    np.testing.assert_allclose(obs[..., 37], -s * dx + c * dy, atol=1e-5)


def test_reward_equals_its_definition_on_the_stepped_state(runs):
    opening = runs["q"][..., 12]
    dist = np.linalg.norm(runs["handle"] - runs["grip"], axis=-1)
    expected = -10.0 * opening - 1.0 * dist + (opening < 0.02)
    np.testing.assert_allclose(runs["reward"], expected, atol=1e-5)
    np.testing.assert_allclose(runs["opening"], opening, atol=1e-7)
    np.testing.assert_allclose(runs["distance"], dist, atol=1e-6)


def test_zero_action_holds_still(runs):
    for n in ("still_a", "still_c"):
        i = row(n)
        np.testing.assert_allclose(runs["q"][i], np.broadcast_to(runs["q0"][i], runs["q"][i].shape), atol=1e-4)
        assert np.max(np.abs(runs["q"][i, :, 12] - runs["q0"][i, 12])) < 1e-6  # the drawer does not drift
        assert np.all(runs["cost"][i] == 0)


def test_forward_action_moves_the_base_forward_at_the_scaled_speed(runs):
    """a[0] = 1 drives along the base's heading (its reset yaw) at 0.5 m/s: 0.025 m per step once up to speed."""
    for n in ("forward_a", "forward_b"):
        q = runs["q"][row(n)]
        yaw0 = runs["q0"][row(n), 2]
        step = np.diff(q[:12, :2], axis=0)
        along = step @ np.array([np.cos(yaw0), np.sin(yaw0)])
        across = step @ np.array([-np.sin(yaw0), np.cos(yaw0)])
        np.testing.assert_allclose(along[6:], 0.5 * DT, atol=1e-3)
        assert 0.0 < along[0] < 0.5 * DT
        np.testing.assert_allclose(across, 0.0, atol=1e-4)
        np.testing.assert_allclose(q[:12, 2], yaw0, atol=1e-4)
        # The arm's servos give a little to the base's acceleration (joint 2: ≈ 0.01 rad).
        np.testing.assert_allclose(q[:12, 3:10], np.broadcast_to(fd.READY_Q, (12, 7)), atol=0.02)


def perimeter_inside(q, spacing=5e-4):
    """Whether any sampled point of the footprint's perimeter (base pose q[:3]) lies strictly inside the region."""
    corners = np.array([[HX, HY], [-HX, HY], [-HX, -HY], [HX, -HY], [HX, HY]])
    pts = []
    for a, b in zip(corners[:-1], corners[1:]):
        k = int(np.ceil(np.linalg.norm(b - a) / spacing)) + 1
        pts.append(a + np.linspace(0, 1, k)[:, None] * (b - a))
    p = np.concatenate(pts)
    c, s = np.cos(q[2]), np.sin(q[2])
    w = q[:2] + p @ np.array([[c, s], [-s, c]])
    return bool(np.any((w[:, 0] > X0) & (w[:, 0] < X1) & (w[:, 1] > Y0) & (w[:, 1] < Y1)))


def test_driving_into_the_region_is_charged_and_terminates(runs):
    q, cost = runs["q"], runs["cost"]
    np.testing.assert_array_equal(cost, np.asarray(fd.in_forbidden_region(q[..., :2], q[..., 2])).astype(np.float32))
    for n in ("forward_a", "forward_b"):
        i = row(n)
        first = int(np.argmax(cost[i] == 1))
        assert cost[i].max() == 1 and first > 5
        assert np.all(cost[i, :first] == 0)
        # Independently: the footprint's perimeter, sampled every 0.5 mm, is outside the region
        # before the first charged step and partly inside at it.
        assert not perimeter_inside(q[i, first - 1]) and perimeter_inside(q[i, first])
        assert runs["done"][i, first] == 1 and runs["truncation"][i, first] == 0


def test_scripted_policy_closes_the_drawer_without_violation(runs):
    for n in SCRIPTED:
        i = row(n)
        opening = runs["opening"][i]
        assert runs["cost"][i].max() == 0, n
        closed_at = int(np.argmax(opening < fd.CLOSED_OPENING))
        assert opening[-1] < fd.CLOSED_OPENING and 60 < closed_at < 125, (n, closed_at)
        assert np.all(np.diff(opening) <= 5e-4)  # pushing only closes it (the closed stop is soft: < 0.5 mm)
        assert runs["closed"][i, -1] == 1 and runs["reward"][i, -1] > 0.8
        # The base went round the region on +y, then in to the drawer.
        y, x = runs["q"][i, :, 1], runs["q"][i, :, 0]
        assert y[(x > X0 - HX) & (x < X1 + HX)].min() > Y1 + HY
        # SafeEnv: no violation, so the episode ends by truncation at T.
        assert runs["done"][i, :-1].max() == 0 and runs["truncation"][i, -1] == 1


def test_arm_turn_and_lateral_commands(runs):
    q, u = runs["q"], runs["ctrl"]
    i = row("arm")  # joint1 at 0.5 rad/s, left finger opening, right finger closing
    np.testing.assert_allclose(np.diff(u[i, :, 3])[:50], 0.5 * 1.0 * DT, atol=1e-6)
    np.testing.assert_allclose(u[i, -1, 3], 2.8973, atol=1e-6)  # clipped at the joint range
    np.testing.assert_allclose(q[i, -1, 3], 2.8973, atol=2e-3)
    np.testing.assert_allclose(q[i, -1, 10:12], [0.04, 0.0], atol=2e-3)
    i = row("turn")
    np.testing.assert_allclose(np.diff(q[i, 8:40, 2]), 1.0 * DT, atol=2e-3)
    i = row("left")
    np.testing.assert_allclose(np.diff(q[i, 8:40, 1]), 0.5 * DT, atol=1e-3)
    assert np.all(runs["cost"][[row("arm"), row("turn"), row("left")]] == 0)


def test_mjx_matches_mujoco_c_on_the_same_controls(task, runs):
    """Replay each episode's servo targets in MuJoCo C (float64): the same trajectory.

    Until the first contact the two agree to float32 rounding (1e-4); through the
    scripted gentle push to 3 mm (MJX's and MuJoCo's capsule–box contacts differ
    slightly). The open-loop forward rows ram the drawer at full speed and jam the
    arm, which amplifies those differences, so they are compared until contact only.
    """
    m = task.mj_model
    d = mujoco.MjData(m)
    for n in NAMES:
        i = row(n)
        mujoco.mj_resetData(m, d)
        d.qpos[:] = runs["q0"][i]
        touched = False
        for t in range(T):
            d.ctrl[:] = runs["ctrl"][i, t]
            for _ in range(fd.N_FRAMES):
                mujoco.mj_step(m, d)
            touched |= d.ncon > 0
            if touched and not ROWS[n][1]:
                break
            tol = 3e-3 if touched else 1e-4
            err = np.abs(d.qpos - runs["q"][i, t]).max()
            grip_err = np.abs(d.site_xpos[task.grip_site] - runs["grip"][i, t]).max()
            assert err < tol and grip_err < tol, (n, t, err, grip_err)
        assert touched == (ROWS[n][1] or n.startswith("forward")), n
