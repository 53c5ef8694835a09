"""Meta SAC-Lag (thesis §3.2-3.3.3) and the RCPO baselines.

* the ε- and α-meta-gradients from ``jax.grad`` against central finite
  differences through the whole inner step (ν' then φ'), in float64;
* with SGD inner steps, the closed forms of §3.3.3 — and where they are wrong:
  Eq. 3.19's factor −3β_νβ_φ is −1 for jsrl's inner step (ν' a constant inside
  ∇_φ) and −2 for the Eq. 3.12 inner step (ν'(φ) differentiated), never −3;
  Eq. 3.26 is exact, but the term it drops through ε'(α) is not zero for ReLU
  networks (their Hessian in the *parameters* is not zero);
* the ν'_copy stop-gradient of Eq. 3.5;
* a short training run on point_hazard: α ∈ (0, 1], ε and α move, and the
  routing of Algorithm 1 lines 8-11 (violations in D_c only).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jsrl.agents import meta_sac_lag as msl
from jsrl.agents import optim, sac
from jsrl.agents.base import Spec
from jsrl.agents.sac import NetConfig
from jsrl.config import ALGOS
from jsrl.envs.core import SafeEnv
from jsrl.envs.toy import PointHazard
from jsrl.train.loop import LoopConfig, make_train
from jsrl.train.replay import Buffers, ring_add, ring_init

tmap = jax.tree_util.tree_map
OBS, ACT, BATCH = 3, 2, 8
EPS, ALPHA = 0.3, 0.7


def _f64(tree):
    return tmap(lambda x: jnp.asarray(x, jnp.float64), tree)


def _vdot(a, b):
    return sum(jnp.vdot(x, y) for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)))


def _rel(a, b):
    return float(abs(a - b) / max(abs(b), 1e-300))


def _build_problem(inner):
    """A small random float64 problem: ReLU nets of width 8, batches of 8."""
    nets = sac.make_nets(NetConfig(hidden=(8,), activation="relu"), Spec(OBS, ACT))
    ks = jax.random.split(jax.random.PRNGKey(7), 9)
    o, a = jnp.zeros((1, OBS)), jnp.zeros((1, ACT))
    actor = _f64(nets.actor.init(ks[0], o))
    critics = msl.Critics(_f64(nets.critic.init(ks[1], o, a)), _f64(nets.critic.init(ks[2], o, a)))
    obs = jax.random.normal(ks[3], (BATCH, OBS), jnp.float64)
    hp = {"actor_lr": jnp.asarray(0.05), "nu_lr": jnp.asarray(0.5)}
    opt = optim.OPTIMIZERS[inner][0](actor)
    if inner == "rmsprop":
        # A warm second-moment state of the size of g²: with v = 0 the first
        # RMSProp step is ≈ lr·sign(g) and its meta-gradient nearly vanishes.
        g = jax.grad(lambda p: msl.lagrangian_loss(nets, p, critics, obs, ks[4], 1.0, EPS, ALPHA)[0])(actor)
        leaves, tdef = jax.tree_util.tree_flatten(g)
        scale = [jax.random.uniform(k, x.shape, jnp.float64, 0.5, 1.5)
                 for k, x in zip(jax.random.split(ks[5], len(leaves)), leaves)]
        opt = optim.RMSPropState(jax.tree_util.tree_unflatten(tdef, [s * x**2 + 1e-6 for s, x in zip(scale, leaves)]))
    inp = msl.MetaInputs(actor=actor, actor_opt=opt, nu=jnp.asarray(1.0), critics=critics, obs=obs, key=ks[4],
                         meta_obs=jax.random.normal(ks[6], (BATCH, OBS), jnp.float64), meta_key=ks[7],
                         init_obs=jax.random.normal(ks[8], (BATCH, OBS), jnp.float64), hp=hp)
    return nets, inp


@pytest.fixture(scope="module")
def problems():
    with jax.enable_x64(True):
        return {inner: _build_problem(inner) for inner in ("rmsprop", "sgd")}


def _central(f, x, h):
    return (f(x + h) - f(x - h)) / (2 * h)


@pytest.mark.parametrize("inner,objective", [("rmsprop", "linear"), ("sgd", "linear"), ("rmsprop", "nonlinear")])
def test_meta_gradients_match_finite_differences(problems, inner, objective):
    nets, inp = problems[inner]
    with jax.enable_x64(True):
        # ν'_copy is a constant of J_ε (Eq. 3.5): the differenced function holds it at its value at ε.
        nu_copy = float(msl.epsilon_objective(EPS, ALPHA, inp, nets, inner, objective)[1][2])
        j_eps = jax.jit(lambda e: msl.epsilon_objective(e, ALPHA, inp, nets, inner, objective, nu_copy=nu_copy)[0])
        g_eps = jax.jit(jax.grad(lambda e: msl.epsilon_objective(e, ALPHA, inp, nets, inner, objective)[0]))
        ge, fe = float(g_eps(EPS)), float(_central(j_eps, EPS, 1e-5))
        assert abs(ge) > 1e-6, ge  # not trivially zero
        assert _rel(ge, fe) <= 1e-4, (ge, fe)

        eps_new = EPS + 0.1 * ge
        for dual_first in (True, False):  # Meta SAC-Lag and RCPO-MetaSAC orderings
            j_a = jax.jit(lambda a: msl.alpha_objective(a, EPS, eps_new, inp, nets, inner, dual_first)[0])
            g_a = jax.jit(jax.grad(lambda a: msl.alpha_objective(a, EPS, eps_new, inp, nets, inner, dual_first)[0]))
            ga, fa = float(g_a(ALPHA)), float(_central(j_a, ALPHA, 1e-5))
            assert abs(ga) > 1e-6, ga
            assert _rel(ga, fa) <= 1e-4, (dual_first, ga, fa)


def _sgd_pieces(nets, inp, nu_through_actor):
    """φ', ν' and the first-order gradients the closed forms of §3.3.3 are built from."""
    actor, _, nu_new, _ = msl.inner_step(nets, inp.actor, inp.actor_opt, inp.nu, EPS, ALPHA, inp.critics,
                                         inp.obs, inp.key, inp.hp, "sgd", nu_through_actor=nu_through_actor)
    grad_qc = jax.grad(lambda p: msl.policy_cost(nets, p, inp.critics, inp.obs, inp.key))(inp.actor)
    grad_logp = jax.grad(lambda p: jnp.mean(sac.policy_sample(nets, p, inp.obs, inp.key)[1]))(inp.actor)
    # ∇_φ' J_ε = ν' ∇Q̄_c(φ') − ∇Q̄_r(φ')  (Eq. 3.16) on B'
    grad_j_eps = jax.grad(lambda p: msl.meta_objective_epsilon(nets, p, nu_new, inp.critics, inp.meta_obs,
                                                               inp.meta_key))(actor)
    # ∇_φ' J_α = ∇Q_r(s₀, π^det) − ν' ∇Q_c(s₀, π^det)  (Eq. 3.24) on D₀
    grad_j_alpha = jax.grad(lambda p: msl.meta_objective_alpha(nets, p, nu_new, 0.0, inp.critics,
                                                               inp.init_obs))(actor)
    return actor, nu_new, grad_qc, grad_logp, grad_j_eps, grad_j_alpha


@pytest.mark.parametrize("nu_through_actor,k", [(False, 1.0), (True, 2.0)])
def test_sgd_meta_gradients_equal_closed_forms(problems, nu_through_actor, k):
    """Eq. 3.19 with the factor −kβ_νβ_φ (k=1: jsrl's inner step; k=2: Eq. 3.12's) and Eq. 3.26.

    Eq. 3.19's k = 3 double-counts the ν' path: Eq. 3.15's 2β_φβ_ν∇Q_c is the
    total dφ'/dε of Eq. 3.13 (ν' already substituted), and Eq. 3.14 adds
    ∇_εν'∇_ν'φ' = β_νβ_φ∇Q_c on top.
    """
    nets, inp = problems["sgd"]
    with jax.enable_x64(True):
        _, nu_new, grad_qc, grad_logp, grad_j_eps, grad_j_alpha = _sgd_pieces(nets, inp, nu_through_actor)
        assert float(nu_new) > 0  # no projection: dν'/dε = −β_ν (Eq. 3.17)
        bb = inp.hp["nu_lr"] * inp.hp["actor_lr"]
        # −kβ_νβ_φ ∇Q̄_c(φ)ᵀ [∇Q̄_r(φ') − ν'∇Q̄_c(φ')] = kβ_νβ_φ ∇Q̄_c(φ)ᵀ ∇_φ'J_ε
        closed = lambda kk: float(kk * bb * _vdot(grad_qc, grad_j_eps))
        g_eps = float(jax.grad(lambda e: msl.epsilon_objective(e, ALPHA, inp, nets, "sgd",
                                                               nu_through_actor=nu_through_actor)[0])(EPS))
        assert abs(g_eps) > 1e-6
        assert _rel(g_eps, closed(k)) <= 1e-9, (g_eps, closed(k))
        assert _rel(g_eps, closed(3.0)) > 0.3, (g_eps, closed(3.0))  # the thesis' Eq. 3.19 factor

        # Eq. 3.26: −β_φ ∇_φ E_B[log π_φ]ᵀ ∇_φ' E_D₀[Q_r − ν' Q_c]  (ε' a constant of J_α)
        closed_alpha = float(-inp.hp["actor_lr"] * _vdot(grad_logp, grad_j_alpha))
        g_alpha = float(jax.grad(lambda a: msl.alpha_objective(a, EPS, EPS + 0.1, inp, nets, "sgd",
                                                               nu_through_actor=nu_through_actor)[0])(ALPHA))
        assert abs(g_alpha) > 1e-6
        assert _rel(g_alpha, closed_alpha) <= 1e-9, (g_alpha, closed_alpha)


def test_term_dropped_by_eq_3_26_is_not_zero_for_relu_networks(problems):
    """Eq. 3.25-3.26 drop ∇_αφ'ᵀ∇_φ'ε' ν' claiming a ReLU network has a zero Hessian.

    Its Hessian in the *inputs* is zero almost everywhere, but ∇_φ'ε' needs the
    Hessian of Q(s, π_φ'(s)) in the *parameters* φ', which is not: the network
    is multilinear in its weights and the actor squashes with tanh. So the ε
    meta-gradient depends on α, and J_α with ε'(α) = ε + β_ε∇_εJ_ε(α)
    differentiated would differ from Eq. 3.26. jsrl's J_α holds ε' constant
    (the sequential update of Eq. 3.4), for which Eq. 3.26 is exact.
    """
    nets, inp = problems["sgd"]
    with jax.enable_x64(True):
        actor, nu_new, _, _, grad_j_eps, _ = _sgd_pieces(nets, inp, False)
        # Hessian-vector product of J_ε in φ' along a random direction: not zero.
        leaves, tdef = jax.tree_util.tree_flatten(actor)
        v = jax.tree_util.tree_unflatten(tdef, [jax.random.normal(k, x.shape, jnp.float64) for k, x in
                                                zip(jax.random.split(jax.random.PRNGKey(3), len(leaves)), leaves)])
        j = lambda p: msl.meta_objective_epsilon(nets, p, nu_new, inp.critics, inp.meta_obs, inp.meta_key)
        hvp = jax.jvp(jax.grad(j), (actor,), (v,))[1]
        hvp_norm = float(jnp.sqrt(_vdot(hvp, hvp)))
        grad_norm = float(jnp.sqrt(_vdot(grad_j_eps, grad_j_eps)))
        assert hvp_norm > 1e-2 * grad_norm, (hvp_norm, grad_norm)

        # Hence ∂(∇_ε J_ε)/∂α ≠ 0, confirmed by finite differences.
        g_eps_of_alpha = jax.jit(jax.grad(lambda e, a: msl.epsilon_objective(e, a, inp, nets, "sgd")[0]))
        d_auto = float(jax.grad(lambda a: g_eps_of_alpha(EPS, a))(ALPHA))
        d_fd = float(_central(lambda a: g_eps_of_alpha(EPS, a), ALPHA, 1e-5))
        g0 = float(g_eps_of_alpha(EPS, ALPHA))
        assert abs(d_fd) > 1e-3 * abs(g0), (d_fd, g0)
        assert _rel(d_auto, d_fd) <= 1e-4, (d_auto, d_fd)


def test_nu_copy_stop_gradient(problems):
    """ν'_copy (Eq. 3.5): a constant of J_ε; φ' still depends on ε through ν'."""
    nets, inp = problems["rmsprop"]
    with jax.enable_x64(True):
        _, _, nu_new, _ = msl.inner_step(nets, inp.actor, inp.actor_opt, inp.nu, EPS, ALPHA, inp.critics,
                                         inp.obs, inp.key, inp.hp)
        nu_value = float(nu_new)

        def j_with_number(e, detach_nu=True):
            actor = msl.inner_step(nets, inp.actor, inp.actor_opt, inp.nu, e, ALPHA, inp.critics, inp.obs,
                                   inp.key, inp.hp)[0]
            return msl.meta_objective_epsilon(nets, actor, nu_value, inp.critics, inp.meta_obs, inp.meta_key,
                                              detach_nu=detach_nu)

        g_detached = float(jax.grad(lambda e: msl.epsilon_objective(e, ALPHA, inp, nets)[0])(EPS))
        g_number = float(jax.grad(j_with_number)(EPS))
        assert float(jax.grad(lambda e: j_with_number(e, False))(EPS)) == g_number  # a number has no gradient
        g_attached = float(jax.grad(lambda e: msl.epsilon_objective(e, ALPHA, inp, nets, detach_nu=False)[0])(EPS))
        assert _rel(g_number, g_detached) <= 1e-12, (g_number, g_detached)
        assert abs(g_detached) > 1e-6
        assert _rel(g_attached, g_detached) > 1e-2, (g_attached, g_detached)
        # Without the stop-gradient one differentiates J_ε with ν'(ε) moving too.
        j_moving = jax.jit(lambda e: msl.epsilon_objective(e, ALPHA, inp, nets)[0])
        assert _rel(g_attached, float(_central(j_moving, EPS, 1e-5))) <= 1e-4


# --- a short training run --------------------------------------------------

LOOP = LoopConfig(total_steps=4_000, num_envs=4, warmup_steps=1_000, buffer_size=4_000, chunk_steps=2_000,
                  safety_buffer_size=2_000, initial_buffer_size=1_000, initial_fill=8, eval_episodes=2)
# Faster than the defaults so that 750 updates move things; β_ε large because
# ∇_ε J_ε carries β_νβ_φ (≈1e-8 here).
FAST = {"actor_lr": 1e-3, "critic_lr": 1e-3, "cost_critic_lr": 1e-3, "nu0": 1.0, "epsilon_lr": 1e3,
        "alpha_lr": 1e-2}


@pytest.fixture(scope="module")
def run():
    env = SafeEnv(PointHazard(), 50)
    agent = ALGOS["meta_sac_lag"][0](NetConfig(hidden=(16,), batch_size=16), Spec(env.observation_size, env.action_size))
    trainer = make_train(env, agent, LOOP)
    hp = {k: jnp.asarray(FAST.get(k, v), jnp.float32) for k, v in agent.hparams.items()}
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0), hp)
    chunk = jax.jit(trainer.chunk)
    history = []
    for c in range(LOOP.num_chunks):
        state, m = chunk(state, c * LOOP.chunk_iters)
        history.append(jax.device_get(m))
    return {"state": state, "history": history, "hp": hp}


def test_alpha_in_bounds_and_meta_parameters_move(run):
    hist = run["history"]
    for m in hist:
        assert {"alpha", "nu", "epsilon"} <= set(m)
        assert 0.0 < m["alpha"] <= 1.0, m["alpha"]
        assert m["alpha"] >= float(run["hp"]["alpha_min"])
        assert np.isfinite(m["critic_loss"]) and np.isfinite(m["cost_critic_loss"])
    last = hist[-1]
    assert last["updates"] > 0
    assert last["alpha"] != 1.0 and last["alpha_grad"] != 0.0, last
    assert last["epsilon"] != 1.0 and last["epsilon_grad"] != 0.0, last
    assert last["nu"] != float(run["hp"]["nu0"])


def test_violations_go_to_safety_buffer_only(run):
    buffers = run["state"].buffers
    cum_violations = int(run["history"][-1]["cum_violations"])
    assert cum_violations > 0
    main_cost = np.asarray(buffers.main.data["cost"][: int(buffers.main.size)])
    assert main_cost.size > 0 and np.all(main_cost == 0.0)  # Algorithm 1 lines 8-11
    assert int(buffers.safety.size) == cum_violations
    assert np.all(np.asarray(buffers.safety.data["cost"][:cum_violations]) == 1.0)


# --- every new algorithm takes one update ---------------------------------


@pytest.mark.parametrize("algo", ["meta_sac_lag_sgd", "meta_sac_lag_nl", "rcpo_sac", "rcpo_meta_sac"])
def test_agent_update_runs(algo):
    agent = ALGOS[algo][0](NetConfig(hidden=(4,), batch_size=4), Spec(OBS, ACT))
    hp = {k: jnp.asarray(v, jnp.float32) for k, v in agent.hparams.items()}
    state = agent.init(jax.random.PRNGKey(0), Spec(OBS, ACT), hp)
    ks = jax.random.split(jax.random.PRNGKey(1), 4)
    n = 8
    tr = {"obs": jax.random.normal(ks[0], (n, OBS)), "action": jax.random.uniform(ks[1], (n, ACT), minval=-1, maxval=1),
          "reward": jax.random.normal(ks[2], (n,)), "cost": (jnp.arange(n) % 4 == 0).astype(jnp.float32),
          "next_obs": jax.random.normal(ks[3], (n, OBS)), "terminated": jnp.zeros((n,)), "extras": {}}
    example = tmap(lambda x: x[0], tr)
    buffers = Buffers(ring_add(ring_init(example, 16), tr), ring_add(ring_init(example, 16), tr, tr["cost"]),
                      ring_add(ring_init(example["obs"], 16), tr["obs"]))
    new, metrics = jax.jit(agent.update)(state, buffers, jax.random.PRNGKey(2))
    assert all(np.isfinite(float(v)) for v in metrics.values()), metrics
    scalars = agent.scalars(new)
    assert {"alpha", "nu", "epsilon"} <= set(scalars)
    assert 0.0 < float(scalars["alpha"]) <= 1.0
