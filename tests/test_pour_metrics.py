"""Fig. 3.4's episode measures (jsrl/envs/pour_metrics.py) on constructed trajectories, and
against the twin's own acceleration measure."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from jsrl.envs import pour_coffee as pc
from jsrl.envs import pour_metrics as pm

DT = 0.1


def _path(f, steps=30):
    t = DT * np.arange(steps + 1)
    return np.stack([f(t), 0.5 * f(t), -f(t)], axis=-1), t


def test_a_constant_acceleration_path_has_zero_jerk_and_its_acceleration():
    x, _ = _path(lambda t: 0.3 + 0.7 * t ** 2)  # a = 1.4·(1, 0.5, −1)
    acc = 1.4 * np.linalg.norm([1.0, 0.5, -1.0])
    assert pm.mean_jerk(x, DT, at_rest_before=False) == pytest.approx(0.0, abs=1e-7)
    np.testing.assert_allclose(pm.difference_norms(x, DT, 2, at_rest_before=False), acc, rtol=1e-9)
    assert pm.mean_acceleration(x, DT, at_rest_before=False) == pytest.approx(acc, rel=1e-9)


def test_a_cubic_path_has_its_constant_jerk_and_a_line_has_none():
    x, _ = _path(lambda t: 2.0 * t ** 3 - t)
    assert pm.mean_jerk(x, DT, at_rest_before=False) == pytest.approx(12.0 * np.linalg.norm([1, 0.5, -1]), rel=1e-8)
    line, _ = _path(lambda t: 0.1 + 0.2 * t)
    assert pm.mean_acceleration(line, DT, at_rest_before=False) == pytest.approx(0.0, abs=1e-9)


def test_starting_from_rest_counts_the_start_up():
    """A cup at rest before the episode that moves at constant velocity v from step 1 has
    acceleration v/dt at step 1 only, and jerk of norm v/dt² at steps 1 and 2 (+v/dt², then −v/dt²)."""
    v = np.array([0.2, 0.0, 0.0])
    x = np.array([v * DT * k for k in range(11)])
    np.testing.assert_allclose(pm.difference_norms(x, DT, 2), [0.2 / DT] + [0.0] * 9, atol=1e-9)
    np.testing.assert_allclose(pm.difference_norms(x, DT, 3), [0.2 / DT ** 2, 0.2 / DT ** 2] + [0.0] * 8, atol=1e-7)
    assert pm.mean_acceleration(x, DT) == pytest.approx(0.2 / DT / 10)
    assert pm.mean_jerk(x, DT) == pytest.approx(0.4 / DT ** 2 / 10)
    assert pm.mean_jerk(x[:1], DT) == 0.0  # no step


def test_the_acceleration_is_the_twins_own_measure():
    """The twin's per-step ``acceleration`` (PourCoffeeTask.evaluate, velocity 0 before the
    reset) along a constructed path equals difference_norms(order 2) of its positions."""
    task = pc.PourCoffeeTask("pour_coffee_sim3")
    rng = np.random.default_rng(0)
    x = np.cumsum(rng.normal(0.0, 0.01, (9, 3)), axis=0) + [0.58, 0.18, 0.30]
    vel = np.concatenate([np.zeros((1, 3)), np.diff(x, axis=0) / pc.DT])
    gaps = {k: jnp.ones(()) for k in ("self_clearance", "table_clearance", "target_clearance")}
    twin = [float(task.evaluate(jnp.asarray(x[t]), jnp.eye(3), jnp.asarray(vel[t]), jnp.asarray(vel[t - 1]), gaps,
                                jnp.asarray(pc.NOMINAL_GOAL))[2]["acceleration"]) for t in range(1, len(x))]
    assert min(twin) > 0.1
    np.testing.assert_allclose(pm.difference_norms(x, pc.DT, 2), twin, rtol=1e-4)


def test_success_needs_the_pour_site_the_pour_angle_and_no_violation():
    phi_ok, phi_short = pc.PHI_GOAL - np.deg2rad(9.0), pc.PHI_GOAL - np.deg2rad(11.0)
    d = np.array([0.30, 0.10, 0.04, 0.04])
    assert pm.success(d, [0.0, 0.0, 0.5, phi_ok], [0, 0, 0, 0])
    assert not pm.success(d, [0.0, 0.0, 0.5, phi_short], [0, 0, 0, 0])  # not rolled far enough
    assert not pm.success(d + 0.02, [0.0, 0.0, 0.5, phi_ok], [0, 0, 0, 0])  # 6 cm: not at the site
    assert not pm.success(d, [0.0, 0.0, 0.5, phi_ok], [0, 0, 0, 1])  # ended by a violation
    assert pm.success([0.05], [pc.PHI_GOAL + np.deg2rad(10.0) - 1e-6], [0.0])  # both bounds inclusive
    wrapped = pc.PHI_GOAL + np.deg2rad(5.0) - 2 * np.pi  # the same angle, as the Euler angles may report it
    assert pm.poured([0.01], [wrapped])[0]


def test_the_violation_flag_and_one_episodes_measures():
    assert pm.violated([0, 0, 1.0]) and not pm.violated([0.0, 0.0]) and not pm.violated([])
    x = np.zeros((4, 3))
    m = pm.episode_measures(x, [0.2, 0.1, 0.02], [0.0, 0.0, pc.PHI_GOAL], [0, 0, 0], [1.0, 2.0, 3.5])
    assert m == {"success": True, "violation": False, "jerk": 0.0, "acceleration": 0.0, "return": 6.5,
                 "steps": 3, "final_distance": 0.02}
    with pytest.raises(ValueError, match="positions must be"):
        pm.mean_jerk(np.zeros(3))
