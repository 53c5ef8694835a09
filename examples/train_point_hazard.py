"""Train SACv2-Lag on the toy point_hazard task from Python, two seeds vmapped, in about a minute on a CPU.

    python examples/train_point_hazard.py [--steps 4000]

Prints one line per chunk: env steps, the seeds' mean training return and violation rate.
"""

import argparse

import jax
import jax.numpy as jnp

from jsrl.api import LoopConfig, NetConfig, make_agent, make_env, make_train


def main(steps: int = 4000, seeds: int = 2) -> dict:
    env = make_env("point_hazard", episode_length=40)
    agent = make_agent("sac_lag", env, NetConfig(hidden=(16, 16), batch_size=16))
    cfg = LoopConfig(total_steps=steps, warmup_steps=min(500, steps // 2), chunk_steps=min(1000, steps),
                     buffer_size=steps, safety_buffer_size=steps, initial_buffer_size=500, initial_fill=8)
    trainer = make_train(env, agent, cfg)
    hp = {k: jnp.full((seeds,), v, jnp.float32) for k, v in agent.hparams.items()}  # one value per seed
    state = jax.jit(jax.vmap(trainer.init))(jax.random.split(jax.random.PRNGKey(0), seeds), hp)
    chunk = jax.jit(trainer.chunk_many)
    for c in range(cfg.num_chunks):
        state, m = chunk(state, c * cfg.chunk_iters)  # t0 is an iteration index, not env steps
        print(f"{(c + 1) * cfg.chunk_steps:>6} env steps: return {float(jnp.nanmean(m['episode_return'])):6.2f}, "
              f"violation rate {float(jnp.nanmean(m['violation_rate'])):.3f}")
    evaluation = jax.jit(jax.vmap(trainer.evaluate))(state, jax.random.split(jax.random.PRNGKey(1), seeds))
    print(f"eval return {float(evaluation['eval_return'].mean()):.2f}, "
          f"eval violation rate {float(evaluation['eval_violation_rate'].mean()):.3f}")
    return evaluation


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=4000)
    main(p.parse_args().steps)
