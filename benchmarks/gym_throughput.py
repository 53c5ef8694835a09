"""Env steps/s of ``jsrl.gym.make_vec`` (one jitted call steps all N envs) as a Gymnasium user sees them.

    python benchmarks/gym_throughput.py [--env walker_velocity] [--backend mjx] [--sizes 1,4,...,4096] [--steps 100]

Per N: reset, one untimed step (the compile), then ``--steps`` timed steps with uniform random numpy
actions (their sampling and the numpy conversion of obs/reward/flags/cost included). One line per N
on stderr, one JSON line on stdout. Runs on whatever device JAX picks (CPU or GPU).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import jax
import numpy as np


def measure(name: str, backend: str | None, n: int, steps: int, seed: int = 0) -> dict:
    """Steps/s of ``steps`` NEXT_STEP vector steps of ``n`` envs (after one untimed, compiling step)."""
    import jsrl.gym

    env = jsrl.gym.make_vec(name, num_envs=n, backend=backend)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    t = time.perf_counter()
    env.step(env.action_space.sample())
    compile_s = time.perf_counter() - t
    t = time.perf_counter()
    ends = 0
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        ends += int(term.sum() + trunc.sum())
    wall = time.perf_counter() - t
    return {"num_envs": n, "steps": steps, "wall_s": wall, "env_steps_per_s": n * steps / wall,
            "first_step_s": compile_s, "episode_ends": ends}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="walker_velocity")
    p.add_argument("--backend", default=None)
    p.add_argument("--sizes", default="1,4,16,64,256,1024,4096")
    p.add_argument("--steps", type=int, default=100)
    args = p.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",")]
    rows = []
    for n in sizes:
        row = measure(args.env, args.backend, n, args.steps)
        rows.append(row)
        print(f"N={n:5d}: {row['env_steps_per_s']:12,.0f} env steps/s  (first step {row['first_step_s']:.1f} s)",
              file=sys.stderr, flush=True)
    print(json.dumps({"env": args.env, "backend": args.backend, "device": str(jax.devices()[0]), "rows": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
