"""jsrl.gym (jsrl tasks as Gymnasium envs), jsrl.envs.gym (Gymnasium envs as SafeEnvs), the MuJoCo C
tasks against their MJX twins, and python -m jsrl.evaluate."""

import json

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import jsrl.gym as jg
from jsrl.envs import make_env
from jsrl.envs.gym import from_gymnasium

# Agreement of the C engine with MJX on walker_velocity, random actions from the same reset:
# both integrate the same model; MJX in float32, C in float64, so they drift apart by float32
# rounding amplified by the contacts (measured, 3 seeds x 5 tasks: docs/gymnasium.md).
OBS_RTOL = 2e-3
REWARD_ATOL = 1e-3


def _rollout(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [(obs, 0.0, False, False, 0.0)]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, term, trunc, info["cost"]))
        if term or trunc:
            break
    return out


@pytest.mark.parametrize("name, backend", [("point_hazard", "mjx"), ("walker_velocity_mujoco", "mujoco")])
def test_env_checker_passes(name, backend):
    env = gymnasium.make(f"jsrl/{name}")
    check_env(env.unwrapped, skip_render_check=True)
    assert env.unwrapped.backend == backend


@pytest.mark.slow  # an MJX compile: ~30 s on an idle 2-core CPU
def test_env_checker_passes_an_mjx_task_that_the_c_engine_follows():
    mjx_env = gymnasium.make("jsrl/walker_velocity").unwrapped
    check_env(mjx_env, skip_render_check=True)
    c_env = jg.make("walker_velocity_mujoco")
    actions = np.random.default_rng(2).uniform(-1, 1, (30, 6)).astype(np.float32)
    a, b = _rollout(mjx_env, 5, actions), _rollout(c_env, 5, actions)
    assert len(a) == len(b)
    np.testing.assert_array_equal(a[0][0], b[0][0])  # the same initial state
    for (o1, r1, te1, tr1, c1), (o2, r2, te2, tr2, c2) in zip(a[1:], b[1:]):
        assert np.max(np.abs(o1 - o2)) <= OBS_RTOL * (1 + np.max(np.abs(o2)))
        assert abs(r1 - r2) <= REWARD_ATOL
        assert (te1, tr1, c1) == (te2, tr2, c2)


def test_single_env_is_the_safe_env_rollout_step_by_step():
    env = jg.make("point_hazard", episode_length=25)
    safe = make_env("point_hazard", "mjx", episode_length=25)
    rng = np.random.default_rng(0)
    actions = rng.uniform(0.0, 1.0, (40, 2)).astype(np.float32)  # towards the hazard: an episode ends
    got = _rollout(env, 7, actions)
    key = gymnasium.utils.seeding.np_random(7)[0].integers(0, 2**32, size=2, dtype=np.uint32)
    state = safe.reset(jnp.asarray(key))
    np.testing.assert_array_equal(got[0][0], np.asarray(state.obs))
    for (obs, r, term, trunc, cost), a in zip(got[1:], actions):
        state = safe.step(state, jnp.asarray(a))
        np.testing.assert_allclose(obs, np.asarray(state.obs), rtol=1e-6, atol=1e-6)
        assert r == pytest.approx(float(state.reward), abs=1e-5)
        assert cost == float(state.info["cost"])
        assert term == (float(state.done) > 0 and float(state.info["truncation"]) == 0)
        assert trunc == (float(state.info["truncation"]) > 0)
    assert got[-1][2] or got[-1][3]


def test_vector_env_is_sync_vector_env_of_single_envs_with_next_step_autoreset():
    n, length = 4, 20
    vec = gymnasium.make_vec("jsrl/point_hazard", num_envs=n, episode_length=length)
    assert isinstance(vec, jg.JsrlVectorEnv) and vec.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.NEXT_STEP
    ref = gymnasium.vector.SyncVectorEnv([lambda: jg.make("point_hazard", episode_length=length)] * n)
    o1, _ = vec.reset(seed=3)
    o2, _ = ref.reset(seed=3)
    np.testing.assert_array_equal(o1, o2)
    rng = np.random.default_rng(1)
    ends = {"terminated": 0, "truncated": 0, "reset steps": 0}
    for t in range(80):
        a = np.stack([rng.uniform(0.0, 1.0, n), rng.uniform(-0.2, 0.2, n)], 1).astype(np.float32)  # at the hazard
        was_done = vec._autoreset.copy()
        obs, rew, term, trunc, info = vec.step(a)
        r_obs, r_rew, r_term, r_trunc, r_info = ref.step(a)
        np.testing.assert_allclose(obs, r_obs, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(rew, r_rew, atol=1e-5)
        np.testing.assert_array_equal(term, r_term)
        np.testing.assert_array_equal(trunc, r_trunc)
        np.testing.assert_array_equal(info["cost"], r_info.get("cost", np.zeros(n)))
        np.testing.assert_array_equal(term, info["cost"] > 0)  # terminated is exactly a violation
        assert np.all(rew[was_done] == 0) and not (term | trunc)[was_done].any()
        ends["terminated"] += term.sum()
        ends["truncated"] += trunc.sum()
        ends["reset steps"] += was_done.sum()
    assert min(ends.values()) > 0, ends


def test_c_task_vmaps_over_envs_and_seeds():
    env = make_env("hopper_velocity_mujoco", "mujoco", episode_length=5)
    first = lambda k: env.step(env.reset(k), jnp.full(env.action_size, 0.5)).obs  # noqa: E731
    keys = jax.random.split(jax.random.PRNGKey(0), 6).reshape(2, 3, 2)
    batched = np.asarray(jax.jit(jax.vmap(jax.vmap(first)))(keys))  # seeds x envs, as the training loop
    one = np.asarray(jax.jit(first)(keys[1, 2]))
    np.testing.assert_array_equal(batched[1, 2], one)
    assert not np.array_equal(batched[0, 0], batched[1, 2])


def test_a_c_task_trains_with_its_twins_default_hyperparameters():
    from jsrl.config import default_hparams

    assert default_hparams("sac_lag", "humanoid_velocity_mujoco") == default_hparams("sac_lag", "humanoid_velocity")
    assert default_hparams("sac_lag", "humanoid_velocity")["epsilon"] != default_hparams("sac_lag", "walker_velocity")["epsilon"]


def _pendulum_cost(obs, reward, terminated, info):
    return float(obs[2] > 6.0)  # angular velocity above 6 rad/s


def test_from_gymnasium_steps_the_wrapped_env_in_order_inside_a_scan():
    env = from_gymnasium("Pendulum-v1", _pendulum_cost, episode_length=30)
    actions = jnp.asarray(np.random.default_rng(3).uniform(-1, 1, (30, 1)), jnp.float32)

    def scan(key):
        def f(s, a):
            s = env.step(s, a)
            return s, (s.obs, s.reward, s.info["cost"], s.done)
        s0 = env.reset(key)
        return s0.obs, jax.lax.scan(f, s0, actions)[1]

    key = jax.random.PRNGKey(4)
    obs0, (obs, rew, cost, done) = jax.jit(scan)(key)
    ref = gymnasium.make("Pendulum-v1")
    o, _ = ref.reset(seed=int(np.asarray(key)[-1]))
    np.testing.assert_allclose(np.asarray(obs0), o, rtol=1e-6)
    for t, a in enumerate(np.asarray(actions)):
        o, r, *_ = ref.step(2.0 * a)  # [-1, 1] onto Pendulum's [-2, 2]
        np.testing.assert_allclose(np.asarray(obs[t]), o, rtol=1e-5, atol=1e-6)
        assert float(rew[t]) == pytest.approx(r, abs=1e-4)
        assert float(cost[t]) == _pendulum_cost(o, r, False, {})
    assert float(done[-1]) == 1.0


@pytest.mark.parametrize("args, message", [
    (("Pendulum-v1", None), "needs cost_fn"),
    (("NoSuchEnv-v0", _pendulum_cost), "unknown Gymnasium id 'NoSuchEnv-v0'"),
    (("CartPole-v1", _pendulum_cost), "Discrete(2) is not a 1-D Box"),
    (("FrozenLake-v1", _pendulum_cost), "observation space Discrete(16) is not a Box"),
])
def test_from_gymnasium_refuses_with_one_line(args, message):
    with pytest.raises(ValueError, match=r"^[^\n]*$") as e:
        from_gymnasium(*args)
    assert message in str(e.value)


def test_a_wrapped_env_refuses_a_batch_and_an_unbounded_action():
    env = from_gymnasium("Pendulum-v1", _pendulum_cost)
    with pytest.raises(ValueError, match="one env and cannot be vmapped over 2"):
        jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), 2))
    unbounded = gymnasium.make("Pendulum-v1")
    unbounded.action_space = gymnasium.spaces.Box(-np.inf, np.inf, (1,), np.float32)
    with pytest.raises(ValueError, match="infinite bounds"):
        from_gymnasium(unbounded, _pendulum_cost)
    with pytest.raises(ValueError, match="unknown env"):
        jg.make("nope")


@pytest.mark.slow
@pytest.mark.parametrize("name, steps", [("hopper_velocity", 30), ("halfcheetah_velocity", 10)])
def test_c_engine_follows_the_mjx_twin(name, steps):
    # Ant and humanoid are not here: their twin's one-iteration Newton solve is unconverged and the
    # engines part within ~10 steps (docs/gymnasium.md).
    mjx_env, c_env = jg.make(name), jg.make(name + "_mujoco")
    actions = np.random.default_rng(2).uniform(-1, 1, (steps, c_env.action_space.shape[0])).astype(np.float32)
    a, b = _rollout(mjx_env, 5, actions), _rollout(c_env, 5, actions)
    assert len(a) == len(b)
    for (o1, r1, te1, tr1, c1), (o2, r2, te2, tr2, c2) in zip(a[1:], b[1:]):
        assert np.max(np.abs(o1 - o2)) <= OBS_RTOL * (1 + np.max(np.abs(o2)))
        assert abs(r1 - r2) <= REWARD_ATOL
        assert (te1, tr1, c1) == (te2, tr2, c2)


@pytest.mark.slow
def test_evaluate_reports_a_trained_run_on_another_episode_length(tmp_path, capsys):
    from jsrl.evaluate import main as evaluate
    from jsrl.policy import load_policy
    from jsrl.run import main as run

    out = str(tmp_path / "run")
    assert run(["--algo", "sac_lag", "--env", "point_hazard", "--seeds", "1", "--steps", "200", "--set",
                "chunk_steps=200", "--set", "warmup_steps=100", "--set", "hidden=16", "--set", "batch_size=8",
                "--set", "episode_length=40", "--set", "eval_episodes=1", "--set", "initial_fill=2",
                "--set", "safety_buffer_size=200", "--set", "initial_buffer_size=200", "--out", out]) == 0
    capsys.readouterr()
    assert evaluate([out, "--env", "point_hazard", "--episodes", "2", "--episode-length", "25"]) == 0
    captured = capsys.readouterr()
    result = json.loads(captured.out.strip().splitlines()[-1])
    (row,) = result["runs"]
    assert "run 0 (seed 0" in captured.err
    # The deterministic policy, stepped by hand from the evaluation's reset keys.
    policy = load_policy(out, 0)
    env = make_env("point_hazard", "mjx", episode_length=25)
    k_reset, _ = jax.random.split(jax.random.PRNGKey(0))
    returns, violated = [], []
    for key in jax.random.split(k_reset, 2):
        s, ret, v = env.reset(key), 0.0, 0.0
        for _ in range(25):
            s = env.step(s, jnp.asarray(policy.act(np.asarray(s.obs))))
            ret, v = ret + float(s.reward), max(v, float(s.info["cost"]))
            if float(s.done):
                break
        returns.append(ret)
        violated.append(v)
    assert row["eval_return"] == pytest.approx(np.mean(returns), abs=1e-3)
    assert row["eval_violation_rate"] == pytest.approx(np.mean(violated))
    for argv, message in (([out, "--env", "walker_velocity"], "has observation 17"),
                          ([out, "--env", "nope"], "unknown env 'nope'"),
                          ([str(tmp_path), "--env", "point_hazard"], "no config.json")):
        assert evaluate(argv) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("error:") and message in err and "\n" not in err
