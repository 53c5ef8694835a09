"""How far ``mjx_fast`` (Newton, 1 iteration, 4 line-search steps) moves the physics from ``mjx``.

    python benchmarks/solver_agreement.py

From 300 states along a random-action trajectory (restarted at every episode end)
both backends take the same one step; printed: the typical size of one step's
change of q and qd under ``mjx`` and the difference between the two backends'
next states (median and 95th percentile).
"""
import jax, jax.numpy as jnp, numpy as np
from jsrl.envs import make_env
for name in ["walker_velocity", "hopper_velocity", "halfcheetah_velocity"]:
    a = make_env(name, backend="mjx"); f = make_env(name, backend="mjx_fast")
    sa = jax.jit(a.step); sf = jax.jit(f.step)
    s = jax.jit(a.reset)(jax.random.PRNGKey(0))
    acts = jax.random.uniform(jax.random.PRNGKey(1), (300, a.action_size), minval=-1, maxval=1)
    errs=[]; dq=[]; dv=[]; verr=[]
    for i in range(300):
        n1 = sa(s, acts[i]); n2 = sf(s, acts[i])
        q0=s.pipeline_state.q; q1=n1.pipeline_state.q; q2=n2.pipeline_state.q
        v1=n1.pipeline_state.qd; v2=n2.pipeline_state.qd; v0=s.pipeline_state.qd
        errs.append(float(jnp.linalg.norm(q1-q2))); dq.append(float(jnp.linalg.norm(q1-q0)))
        verr.append(float(jnp.linalg.norm(v1-v2))); dv.append(float(jnp.linalg.norm(v1-v0)))
        s = n1 if float(n1.done)==0 else jax.jit(a.reset)(jax.random.PRNGKey(i))
    e=np.array(errs); d=np.array(dq); ve=np.array(verr); vd=np.array(dv)
    print(name, "one-step |dq| median %.2e, |q_mjx - q_fast| median %.2e p95 %.2e; |dqd| median %.2e, |qd diff| median %.2e p95 %.2e" % (np.median(d), np.median(e), np.percentile(e,95), np.median(vd), np.median(ve), np.percentile(ve,95)))
