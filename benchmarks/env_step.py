"""Milliseconds per env step of a raw task, per backend and batch size.

    python benchmarks/env_step.py --env walker_velocity --backend mjx,mjx_fast,warp \
        --batch 8,64,1024 --steps 200 --out env_step.json

For each (backend, batch): ``jit(vmap(reset))`` once, then ``jit`` of a ``lax.scan`` of
``--steps`` calls of ``vmap(env.step)`` (uniform random actions in [-1, 1], no resets: a finished
episode keeps being stepped, as the timing only needs the physics). The scan is compiled and
called once untimed, then ``--repeats`` timed calls; ``ms_per_step`` is the median call divided by
``--steps``. Compile time is reported apart. ``--steps 2 --batch 2 --repeats 1`` is a CPU dry run.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time

import jax

from throughput import device_name  # benchmarks/ is on sys.path when a script here runs


def measure(env_name: str, backend: str, batch: int, steps: int, repeats: int) -> dict:
    from jsrl.envs import make_env

    env = make_env(env_name, backend=backend)
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch))

    def run(state, key):
        def body(s, k):
            a = jax.random.uniform(k, (batch, env.action_size), minval=-1.0, maxval=1.0)
            return jax.vmap(env.step)(s, a), None

        return jax.lax.scan(body, state, jax.random.split(key, steps))[0]

    key = jax.random.PRNGKey(1)
    t = time.time()
    compiled = jax.jit(run).lower(state, key).compile()
    compile_s = time.time() - t
    jax.block_until_ready(compiled(state, key))
    walls = []
    for _ in range(repeats):
        t = time.time()
        jax.block_until_ready(compiled(state, key))
        walls.append(time.time() - t)
    return {"env": env_name, "backend": backend, "batch": batch, "steps": steps,
            "ms_per_step": round(1e3 * statistics.median(walls) / steps, 4), "compile_s": round(compile_s, 1)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="walker_velocity")
    p.add_argument("--backend", default="mjx,mjx_fast,warp", help="comma-separated backends")
    p.add_argument("--batch", default="8,64,1024", help="comma-separated numbers of envs stepped together")
    p.add_argument("--steps", type=int, default=200, help="env steps per timed call")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--out", help="write results as JSON here")
    a = p.parse_args(argv)
    out = {"device": device_name(), "host": platform.node(), "jax": jax.__version__, "results": []}
    print(f"# device {out['device']} jax {jax.__version__}", flush=True)
    for backend in a.backend.split(","):
        for batch in (int(b) for b in a.batch.split(",")):
            r = measure(a.env, backend, batch, a.steps, a.repeats)
            out["results"].append(r)
            print(json.dumps(r), flush=True)
    if a.out:
        with open(a.out, "w") as f:
            json.dump(out, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
