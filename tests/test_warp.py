"""``--backend warp`` against ``mjx``: the same states give the same physics (docs/backends.md).

Skipped only where warp-lang is absent (the refusal without it is tested either way).
"""

import json

import jax
import jax.numpy as jnp
import numpy as np
import mujoco
import pytest
from etils import epath

from jsrl.envs import locomotion as loco
from jsrl.envs import make_env, warp_physics

needs_warp = pytest.mark.skipif(not warp_physics.warp_installed(), reason="warp-lang is not installed")

B, N = 2, 8  # envs under vmap, env steps under lax.scan
# Float32 round-off between two solvers of the same equations, after N env steps (docs/backends.md).
TOL = {"q": 1e-4, "qd": 1e-2, "reward": 1e-3}


def _rollout(env):
    """jit(vmap(reset, then N env steps under lax.scan)) -> per-step (q, qd, reward, cost, done)."""
    def one(key):
        def body(s, k):
            s = env.step(s, jax.random.uniform(k, (env.action_size,), minval=-1.0, maxval=1.0))
            return s, (s.pipeline_state.q, s.pipeline_state.qd, s.reward, s.info["cost"], s.done)

        return jax.lax.scan(body, env.reset(key), jax.random.split(jax.random.PRNGKey(7), N))[1]

    return jax.jit(jax.vmap(one))(jax.random.split(jax.random.PRNGKey(0), B))


@pytest.fixture(scope="module")
def walker():
    return {b: jax.device_get(_rollout(make_env("walker_velocity", b))) for b in ("warp", "mjx")}


@needs_warp
def test_walker_matches_mjx_under_vmap_and_scan(walker):
    (q, qd, r, c, d), (q0, qd0, r0, c0, d0) = walker["warp"], walker["mjx"]
    assert q.shape == (B, N, 9)
    assert np.abs(q - q0).max() < TOL["q"] and np.abs(qd - qd0).max() < TOL["qd"]
    assert np.abs(r - r0).max() < TOL["reward"]
    np.testing.assert_array_equal(c, c0)
    np.testing.assert_array_equal(d, d0)
    assert np.abs(q[:, -1] - q[:, 0]).max() > 100 * TOL["q"]  # the walker moved: the comparison is not vacuous


@needs_warp
def test_a_batch_of_states_selects_and_nests_like_mjx_states():
    """What the training loop does to env states: vmap over runs of vmap over envs, and
    ``jnp.where`` between two batches (auto-reset). Every leaf is per world, so both work, and
    the nested batch steps as the same worlds flattened."""
    env = make_env("walker_velocity", "warp")
    keys = jax.random.split(jax.random.PRNGKey(1), 4).reshape(2, 2, -1)
    reset = jax.jit(jax.vmap(jax.vmap(env.reset)))
    nested, fresh = reset(keys), reset(keys[::-1])
    done = jnp.array([[True, False], [False, True]])
    mixed = jax.tree.map(lambda a, b: jnp.where(done.reshape(done.shape + (1,) * (a.ndim - 2)), a, b), fresh, nested)
    np.testing.assert_array_equal(mixed.obs[0, 0], fresh.obs[0, 0])
    np.testing.assert_array_equal(mixed.obs[0, 1], nested.obs[0, 1])
    action = jnp.full((2, 2, env.action_size), 0.5)
    step2 = jax.jit(jax.vmap(jax.vmap(env.step)))(mixed, action)
    flat = jax.tree.map(lambda x: x.reshape((4,) + x.shape[2:]), mixed)
    step1 = jax.jit(jax.vmap(env.step))(flat, action.reshape(4, -1))
    np.testing.assert_allclose(step2.obs.reshape(4, -1), step1.obs, rtol=0, atol=1e-6)
    assert not np.allclose(step1.obs, flat.obs)


@needs_warp
def test_warp_steps_the_systems_solver_options_and_the_xml_solver_on_every_task():
    """mj_model_of carries what a task set on ``sys.opt``; warp's ant is the XML's full solve,
    where mjx's ant takes brax's 1-iteration setting (docs/backends.md)."""
    sys = loco.LocomotionTask(loco.SPECS["walker_velocity"], "mjx").sys
    mj = warp_physics.mj_model_of(sys.tree_replace({"opt.iterations": 3, "opt.ls_iterations": 7, "opt.timestep": 0.004}))
    assert (mj.opt.iterations, mj.opt.ls_iterations, mj.opt.timestep) == (3, 7, pytest.approx(0.004))
    assert sys.mj_model.opt.iterations != 3  # a copy: the task's own model is untouched
    xml = mujoco.MjModel.from_xml_path(str(epath.resource_path("brax") / "envs/assets/ant.xml"))
    ant = loco.LocomotionTask(loco.SPECS["ant_velocity"], "warp")._pipeline.mj_model
    assert ant.opt.iterations == xml.opt.iterations > 1
    assert int(loco.LocomotionTask(loco.SPECS["ant_velocity"], "mjx").sys.opt.iterations) == 1


def test_without_warp_lang_the_backend_is_refused_in_one_line(monkeypatch, capsys):
    from jsrl.run import main

    monkeypatch.setattr(warp_physics, "warp_installed", lambda: False)
    with pytest.raises(warp_physics.WarpUnavailable, match=r"needs warp-lang: pip install 'jsrl\[warp\]'"):
        make_env("walker_velocity", "warp")
    code = main(["--algo", "sac", "--env", "walker_velocity", "--backend", "warp"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err == ["error: --backend warp needs warp-lang: pip install 'jsrl[warp]'"]


SMOKE = ["--algo", "sac", "--env", "walker_velocity", "--backend", "warp", "--seeds", "1", "--steps", "300",
         "--set", "hidden=16", "--set", "batch_size=8", "--set", "warmup_steps=100", "--set", "chunk_steps=100",
         "--set", "checkpoint_every=100", "--set", "eval_every=300", "--set", "eval_episodes=1",
         "--set", "episode_length=25", "--set", "initial_fill=4"]


@pytest.mark.slow  # about 4 minutes on the 2-core CPU: Warp on the CPU costs ~25 ms a physics step
@needs_warp
def test_sac_trains_on_warp_records_the_backend_and_resumes(tmp_path, capsys):
    """A few hundred sac steps with tiny nets; the run directory names the backend, and a run
    cut after its second checkpoint resumes to the same final metrics."""
    import shutil

    from jsrl.run import main

    full = tmp_path / "full"
    assert main(SMOKE + ["--out", str(full)]) == 0, capsys.readouterr().err
    assert json.loads((full / "config.json").read_text())["options"]["backend"] == "warp"
    rows = (full / "metrics.csv").read_text().splitlines()
    assert len(rows) == 4 and "nan" not in rows[-1].lower()
    cut = tmp_path / "cut"
    shutil.copytree(full, cut)
    (cut / "summary.json").unlink()
    shutil.rmtree(cut / "checkpoints" / "300")
    assert main(["--resume", str(cut)]) == 0, capsys.readouterr().err
    got, want = (json.loads((d / "summary.json").read_text()) for d in (cut, full))
    assert got["runs"] == want["runs"]
