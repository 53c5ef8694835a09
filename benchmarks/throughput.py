"""Env steps/s and compile time of jsrl's training program, with Brax's SAC as a yardstick.

    python benchmarks/throughput.py --algo sac_lag --env walker_velocity \
        --seeds 1,8 --backend mjx,positional --steps 20000 --brax-sac --out bench.json

For every (algo, seeds, backend) it compiles the seed-vmapped chunk once
(timed: ``compile_s``), runs it for ``--steps`` env steps per seed with updates
from the first step (no warm-up: every iteration is a full env step + update),
and reports steady-state env steps/s per seed and in total. ``--brax-sac``
also trains Brax's own SAC (brax.training.agents.sac) on the same task, with
the same batch size, networks (hidden widths), envs per seed and gradient
updates per step, one seed, and reports its own ``training/sps``. ``--group`` times
``--algo``'s algorithms as one group program (``jsrl.run --algo a,b,...``) against each
algorithm's own program, one after another (their ms per iteration summed; ``speedup``);
``--compile-threads N`` compiles those single-algorithm programs N at a time (XLA releases the GIL).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import jax


def device_name() -> str:
    d = jax.devices()[0]
    return f"{d.platform}:{getattr(d, 'device_kind', '')}"


def _settings(steps, num_envs, hidden, batch, updates, chunk_steps, sets):
    return [f"hidden={','.join(map(str, hidden))}", f"batch_size={batch}", f"updates_per_iter={updates}",
            f"chunk_steps={chunk_steps}", "warmup_steps=0", f"buffer_size={max(steps, chunk_steps) + num_envs}", *sets]


def _lower(chunk_many, state):
    """(lowered chunk program, lower_s)."""
    t = time.time()
    return jax.jit(chunk_many, donate_argnums=0).lower(state, 0), time.time() - t


def _finish(lowered):
    """(compiled program, compile_s) of a :func:`_lower` result: its lowering plus its compile."""
    low, lower_s = lowered
    t = time.time()
    compiled = low.compile()
    compile_s = lower_s + time.time() - t
    print(f"# compiled in {compile_s:.1f} s", file=sys.stderr, flush=True)
    return compiled, compile_s


def _compile(chunk_many, state):
    """(compiled chunk program, compile_s): lowered and compiled once, timed."""
    return _finish(_lower(chunk_many, state))


def _time_compiled(compiled, state, loop):
    """(ms per iteration, env steps per run timed) of a compiled chunk program: run once untimed
    (allocations, autotuning), then over the remaining chunks."""
    t = time.time()
    state, m = compiled(state, 0)
    jax.block_until_ready(m)
    print(f"# first chunk (untimed) {time.time() - t:.1f} s", file=sys.stderr, flush=True)
    n_chunks = max(1, loop.num_chunks - 1)
    t = time.time()
    for c in range(1, n_chunks + 1):
        state, m = compiled(state, c * loop.chunk_iters)
    jax.block_until_ready(m)
    wall = time.time() - t
    return 1000 * wall / (n_chunks * loop.chunk_iters), n_chunks * loop.chunk_steps


def _time_chunks(chunk_many, state, loop):
    """(compile_s, ms per iteration, env steps per run timed) of a jitted chunk program."""
    compiled, compile_s = _compile(chunk_many, state)
    return (compile_s, *_time_compiled(compiled, state, loop))


def _prepare(algo, env_name, seeds, backend, steps, num_envs, hidden, batch, updates, chunk_steps, sets):
    """(chunk program, initial state, config) of one algorithm's seed-vmapped training program."""
    from jsrl.config import build_config
    from jsrl.plan import build_trainer

    cfg = build_config(algo, env_name, seeds, _settings(steps, num_envs, hidden, batch, updates, chunk_steps, sets),
                       total_steps=steps, num_envs=num_envs, backend=backend)
    trainer, _, hp, keys = build_trainer(cfg)
    return trainer.chunk_many, jax.jit(jax.vmap(trainer.init))(keys, hp), cfg


def _record(cfg, compile_s, ms, timed):
    seeds, num_envs = cfg.seeds, cfg.loop.num_envs
    per_seed = 1000 * num_envs / ms
    return {
        "impl": "jsrl", "algo": cfg.algo, "env": cfg.env, "backend": cfg.options.backend, "seeds": seeds,
        "num_envs": num_envs, "updates_per_iter": cfg.loop.updates_per_iter, "hidden": list(cfg.net.hidden),
        "batch": cfg.net.batch_size, "compile_s": round(compile_s, 2), "steps_per_s_per_seed": round(per_seed, 1),
        "steps_per_s_total": round(per_seed * seeds, 1), "ms_per_iter": round(ms, 3),
        "timed_env_steps_per_seed": timed,
    }


def time_jsrl(algo, env_name, seeds, backend, steps, num_envs, hidden, batch, updates, chunk_steps, sets=()):
    chunk_many, state, cfg = _prepare(algo, env_name, seeds, backend, steps, num_envs, hidden, batch, updates,
                                      chunk_steps, sets)
    return _record(cfg, *_time_chunks(chunk_many, state, cfg.loop))


def time_separately(algos, env_name, seeds, backend, steps, num_envs, hidden, batch, updates, chunk_steps, sets=(),
                    compile_threads=1):
    """Each algorithm's own program, timed one after another: ``(records, compile wall s)``. The
    programs are lowered one by one, then compiled ``compile_threads`` at a time (XLA releases the
    GIL), so with more than one each record's ``compile_s`` is its time under that contention."""
    prepared = [_prepare(a, env_name, seeds, backend, steps, num_envs, hidden, batch, updates, chunk_steps, sets)
                for a in algos]
    t = time.time()
    lowered = [_lower(c, s) for c, s, _ in prepared]
    with ThreadPoolExecutor(compile_threads) as pool:
        compiled = list(pool.map(_finish, lowered))
    wall = time.time() - t
    records = [_record(cfg, compile_s, *_time_compiled(prog, state, cfg.loop))
               for (prog, compile_s), (_, state, cfg) in zip(compiled, prepared)]
    return records, wall


def time_group(algos, env_name, seeds, backend, steps, num_envs, hidden, batch, updates, chunk_steps, sets=(),
               separate=True, compile_threads=1):
    """The algorithms as one group program (``jsrl.run --algo a,b,...``) against each alone, one
    after another: the separate programs' ms per iteration are summed (a card time-slices
    processes), and ``speedup`` is that sum over the group's; ``separate`` False: the group alone
    (time the members with the plain mode in another call, at the same settings)."""
    from jsrl.agents.base import Spec
    from jsrl.config import ALGOS
    from jsrl.groups import build_group_configs
    from jsrl.train.loop import make_group_train
    from jsrl.plan import batched_hparams, build_env, run_keys, run_table

    cfgs = build_group_configs(list(algos), env_name, seeds,
                               _settings(steps, num_envs, hidden, batch, updates, chunk_steps, sets), [],
                               total_steps=steps, num_envs=num_envs, backend=backend)
    env = build_env(env_name, backend, cfgs[0].options.episode_length)
    agents = [ALGOS[c.algo][0](c.net, Spec(env.observation_size, env.action_size)) for c in cfgs]
    group = make_group_train(env, agents, cfgs[0].loop)
    states = []
    for c, trainer in zip(cfgs, group.members):
        runs = run_table(c)
        keys = run_keys(runs)
        states.append(jax.jit(jax.vmap(trainer.init))(keys, batched_hparams(c, runs)))
    compile_s, ms, timed = _time_chunks(group.chunk_many, tuple(states), cfgs[0].loop)
    del states  # donated
    alone, alone_wall = time_separately(algos, env_name, seeds, backend, steps, num_envs, hidden, batch, updates,
                                        chunk_steps, sets, compile_threads) if separate else ([], 0.0)
    summed = sum(r["ms_per_iter"] for r in alone) or float("nan")
    runs = sum(len(run_table(c)) for c in cfgs)
    return {
        "impl": "jsrl_group", "algos": list(algos), "env": env_name, "backend": backend, "seeds": seeds,
        "runs": runs, "num_envs": num_envs, "updates_per_iter": updates, "hidden": list(hidden), "batch": batch,
        "compile_s": round(compile_s, 2), "ms_per_iter": round(ms, 3),
        "steps_per_s_total": round(1000 * num_envs * runs / ms, 1), "timed_env_steps_per_seed": timed,
        "separate_ms_per_iter_sum": round(summed, 3) if alone else None, "separate_compile_s_sum": round(sum(r["compile_s"] for r in alone), 2),
        "separate_compile_wall_s": round(alone_wall, 2), "compile_threads": compile_threads,
        "speedup": round(summed / ms, 3) if alone else None, "separate": alone,
    }


def time_brax_sac(env_name, backend, steps, num_envs, hidden, batch, updates):
    import jax._src.api as jax_api

    if not hasattr(jax, "device_put_replicated"):  # removed in jax >= 0.10; brax 0.14.2 still calls it
        jax.device_put_replicated = jax_api.device_put_replicated
    from brax.training.agents.sac import networks as sac_networks
    from brax.training.agents.sac import train as sac_train

    from jsrl.envs import make_env

    task = make_env(env_name, backend=backend).task  # the same task, without jsrl's safety wrapper
    sps = []

    def progress(step, metrics):
        if "training/sps" in metrics:
            sps.append(float(metrics["training/sps"]))

    def factory(observation_size, action_size, **kw):
        return sac_networks.make_sac_networks(observation_size, action_size, hidden_layer_sizes=tuple(hidden), **kw)

    t = time.time()
    sac_train.train(
        environment=task, num_timesteps=steps, episode_length=1000, num_envs=num_envs,
        num_eval_envs=1, batch_size=batch, learning_rate=1e-4, discounting=0.99, seed=0,
        num_evals=3, min_replay_size=batch, max_replay_size=steps + batch,
        grad_updates_per_step=updates, network_factory=factory, progress_fn=progress,
    )
    return {
        "impl": "brax_sac", "env": env_name, "backend": backend, "seeds": 1, "num_envs": num_envs,
        "updates_per_iter": updates, "hidden": list(hidden), "batch": batch,
        "steps_per_s_per_seed": round(max(sps), 1) if sps else None, "sps_per_epoch": sps,
        "wall_s_incl_compile": round(time.time() - t, 1),
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algo", default="sac_lag", help="comma-separated algorithms")
    p.add_argument("--env", default="walker_velocity")
    p.add_argument("--seeds", default="1,8", help="comma-separated seed counts")
    p.add_argument("--backend", default="mjx", help="comma-separated backends")
    p.add_argument("--steps", type=int, default=20_000, help="env steps per seed per measurement")
    p.add_argument("--chunk-steps", type=int, default=5_000)
    p.add_argument("--num-envs", type=int, default=1)
    p.add_argument("--updates", type=int, default=1, help="gradient updates per iteration")
    p.add_argument("--hidden", default="256,256,256")
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--group", action="store_true",
                   help="time --algo's algorithms as one group program against each alone (summed)")
    p.add_argument("--group-only", action="store_true", help="with --group: skip timing each algorithm alone")
    p.add_argument("--compile-threads", type=int, default=1,
                   help="compile the single-algorithm programs this many at a time, then time them one by one "
                        "(their compile_s then includes the contention; the wall time is reported apart)")
    p.add_argument("--brax-sac", action="store_true", help="also time Brax's SAC at the same settings")
    p.add_argument("--set", action="append", default=[], help="extra jsrl setting key=value (e.g. unroll=4)")
    p.add_argument("--out", help="write results as JSON here")
    a = p.parse_args(argv)
    hidden = tuple(int(h) for h in a.hidden.split(","))
    results = {"device": device_name(), "host": platform.node(), "jax": jax.__version__, "results": []}
    print(f"# device {results['device']} jax {jax.__version__}", flush=True)
    for backend in a.backend.split(","):
        for seeds in (int(s) for s in a.seeds.split(",")) if a.group else ():
            r = time_group(a.algo.split(","), a.env, seeds, backend, a.steps, a.num_envs, hidden, a.batch, a.updates,
                           min(a.chunk_steps, a.steps), a.set, separate=not a.group_only,
                           compile_threads=a.compile_threads)
            r["sets"] = a.set
            results["results"].append(r)
            print(json.dumps(r), flush=True)
        for seeds in (int(s) for s in a.seeds.split(",")) if not a.group and a.compile_threads > 1 else ():
            rs, wall = time_separately(a.algo.split(","), a.env, seeds, backend, a.steps, a.num_envs, hidden,
                                       a.batch, a.updates, min(a.chunk_steps, a.steps), a.set, a.compile_threads)
            for r in rs:
                r.update(sets=a.set, compile_threads=a.compile_threads, compile_wall_s=round(wall, 2))
                results["results"].append(r)
                print(json.dumps(r), flush=True)
        for algo in a.algo.split(",") if not a.group and a.compile_threads == 1 else ():
            for seeds in (int(s) for s in a.seeds.split(",")):
                r = time_jsrl(algo, a.env, seeds, backend, a.steps, a.num_envs, hidden, a.batch, a.updates,
                              min(a.chunk_steps, a.steps), a.set)
                r["sets"] = a.set
                results["results"].append(r)
                print(json.dumps(r), flush=True)
        if a.brax_sac:
            r = time_brax_sac(a.env, backend, a.steps, a.num_envs, hidden, a.batch, a.updates)
            results["results"].append(r)
            print(json.dumps(r), flush=True)
    if a.out:
        with open(a.out, "w") as f:
            json.dump(results, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
