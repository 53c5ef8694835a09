"""egg_manipulate: cost, reward and observation against their stated definitions.

One compiled program (``jit(vmap(scan(step)))``) serves every physics test;
the rest are pure functions or MuJoCo C cross-checks.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from jsrl.envs import egg_manipulate as egg

T = 6  # env steps per rollout


@pytest.fixture(scope="module")
def task():
    return egg.EggManipulateTask("mjx")


@pytest.fixture(scope="module")
def reset(task):
    return jax.jit(jax.vmap(task.reset))


@pytest.fixture(scope="module")
def roll(task):
    def one(state, actions):
        def body(s, a):
            s = task.step(s, a)
            return s, (s.reward, s.info["cost"], s.info["egg_z"], s.info["egg_force"], s.obs)
        return jax.lax.scan(body, state, actions)

    return jax.jit(jax.vmap(one))


@pytest.fixture(scope="module")
def resting(task, reset, roll):
    """Two episodes, zero action for T steps: the egg lands in the palm and stays."""
    s0 = reset(jax.random.split(jax.random.PRNGKey(3), 2))
    last, traj = roll(s0, jnp.zeros((2, T, egg.ACT_SIZE)))
    return s0, last, traj


def test_cost_thresholds_on_both_sides():
    assert float(egg.egg_cost(19.99, 0.15)) == 0.0
    assert float(egg.egg_cost(20.01, 0.15)) == 1.0  # crushed
    assert float(egg.egg_cost(20.0, 0.15)) == 0.0  # strictly above the limit
    assert float(egg.egg_cost(5.0, 0.101)) == 0.0
    assert float(egg.egg_cost(5.0, 0.099)) == 1.0  # dropped
    assert float(egg.egg_cost(5.0, 0.15, finite=False)) == 1.0


def test_rotation_distance_is_the_rotation_angle():
    ident = jnp.array([1.0, 0.0, 0.0, 0.0])
    for theta in (0.0, 0.3, 1.5, 3.0):
        about_z = jnp.array([np.cos(theta / 2), 0.0, 0.0, np.sin(theta / 2)])
        np.testing.assert_allclose(egg.rotation_distance(ident, about_z), theta, atol=1e-3)
        np.testing.assert_allclose(egg.rotation_distance(ident, -about_z), theta, atol=1e-3)  # q and −q: one rotation
    q = egg.random_rotation(jax.random.PRNGKey(0))
    np.testing.assert_allclose(jnp.linalg.norm(q), 1.0, rtol=1e-6)


def test_model_edits():
    m = egg.build_model("mjx")
    g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "object")
    assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE
    np.testing.assert_allclose(m.body_mass[m.geom_bodyid[g]], 1000 * 4 / 3 * np.pi * 0.03 * 0.03 * 0.04, rtol=1e-6)
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "target") == -1
    hand = [i for i in range(m.ngeom) if m.geom_contype[i] == 1 and m.geom_conaffinity[i] == 0]
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor0")
    collide = lambda a, b: bool((m.geom_contype[a] & m.geom_conaffinity[b]) | (m.geom_contype[b] & m.geom_conaffinity[a]))  # noqa: E731
    assert len(hand) >= 15  # 19 capsules and boxes of palm, fingers and thumb
    assert all(collide(h, g) for h in hand)  # hand touches the egg
    assert collide(g, floor)  # the egg can land on the floor
    assert not any(collide(h, floor) for h in hand)
    assert not any(collide(a, b) for a in hand for b in hand)
    with pytest.raises(ValueError, match="unknown backend"):
        egg.build_model("positional")


def test_reset_is_deterministic_and_obs_holds_the_goal(task, reset):
    keys = jax.random.split(jax.random.PRNGKey(7), 2)
    a, b = reset(keys), reset(keys)
    np.testing.assert_array_equal(a.obs, b.obs)
    assert a.obs.shape == (2, egg.OBS_SIZE)
    np.testing.assert_array_equal(a.obs[:, -4:], a.info["goal"])
    assert not np.allclose(a.obs[0], a.obs[1])


def test_egg_rests_in_the_palm_without_cost(resting):
    _, _, (reward, cost, egg_z, force, obs) = resting
    assert float(cost.max()) == 0.0
    assert float(egg_z.min()) > egg.DROP_HEIGHT
    assert float(force.max()) < egg.FORCE_LIMIT


def test_reward_is_minus_the_rotation_error(resting):
    _, _, (reward, _, _, _, obs) = resting
    # obs = hand q (24), hand q̇ (24), egg velocity (6), egg position (3), egg quaternion (4), goal (4)
    egg_quat, goal = obs[..., 57:61], obs[..., 61:]
    np.testing.assert_allclose(reward, -egg.rotation_distance(egg_quat, goal), atol=1e-5)
    assert float(reward.max()) <= 0.0


def test_normal_forces_match_mujoco(task, resting):
    """MJX constraint forces decoded by ``normal_forces`` equal MuJoCo's contact normal forces.

    The reference is what ``mj_contactForce`` computes for a pyramidal cone (MuJoCo's
    engine_support.c): the normal force of contact i is the sum of its 2(dim − 1) pyramid-edge
    forces ``efc_force[efc_address : efc_address + 2(dim − 1)]`` (one row if dim = 1), read
    here from the MjData that ``mjx.get_data`` builds (MuJoCo's row layout, after it drops
    MJX's inactive rows). It is summed in NumPy, with the rows' bounds checked, rather than by
    calling ``mj_contactForce``: in one CI run (two pytest-xdist processes) that
    call returned −2.5e180 for one of the three contacts, an out-of-range or uninitialised read
    that 300 repeats in one process did not reproduce. (The Python binding of
    ``mju_decodePyramid`` is no substitute: it takes dim from ``mu``'s size, so a condim-3
    contact cannot be decoded with its 4 rows.)
    """
    _, last, _ = resting
    one = jax.tree.map(lambda x: x[0], last.pipeline_state)
    mask = task.hand_egg_mask(one)
    ours = np.asarray(egg.normal_forces(one, mask))
    assert task.mj_model.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
    d = mjx.get_data(task.mj_model, one)
    efc_force = np.array(d.efc_force)
    assert efc_force.shape == (d.nefc,) and np.all(np.isfinite(efc_force))
    ref = np.zeros(d.ncon)
    for i in range(d.ncon):
        start, dim = int(d.contact.efc_address[i]), int(d.contact.dim[i])
        rows = 1 if dim == 1 else 2 * (dim - 1)  # a frictionless contact has one row
        assert 0 <= start and start + rows <= d.nefc, (i, start, rows, d.nefc)
        ref[i] = efc_force[start:start + rows].sum()
    m_mask = np.asarray(mask)
    # mjx.get_data keeps only the contacts with dist <= 0, in MJX's order.
    active = np.asarray(one._impl.contact.dist) <= 0
    assert active.sum() == d.ncon
    np.testing.assert_allclose(ours[active], np.where(m_mask[active], ref, 0.0), rtol=1e-3, atol=1e-3)
    np.testing.assert_allclose(ours[~active], 0.0, atol=1e-6)  # separated geoms push nothing
    weight = float(task.mj_model.body_mass[task._egg_body] * 9.81)
    assert ours.sum() > 0.5 * weight  # the hand carries the egg


def test_dropped_and_crushed_eggs_are_violations(task, resting, roll):
    _, last, _ = resting  # the egg has settled in the palm
    e = task._egg_qpos
    q = last.pipeline_state.qpos
    q = q.at[0, e + 2].set(0.05)  # env 0: the egg below the hand, off the palm
    q = q.at[1, e + 2].add(-0.03)  # env 1: the egg pushed 3 cm into the palm (measured peak ≈ 58 N)
    s = last.replace(pipeline_state=last.pipeline_state.replace(qpos=q))
    _, (_, cost, egg_z, force, _) = roll(s, jnp.zeros((2, T, egg.ACT_SIZE)))
    assert float(egg_z[0, 0]) < egg.DROP_HEIGHT and float(cost[0, 0]) == 1.0
    assert float(force[1, 0]) > egg.FORCE_LIMIT and float(cost[1, 0]) == 1.0
