"""Several algorithms on one task in one compiled program: ``jsrl.run --algo a,b,c``.

Every run of every member steps its envs in one batched env step per iteration
(:func:`jsrl.train.loop.make_group_train`); each member keeps its own run directory
``GROUP/<algo>/`` (config.json, metrics, checkpoints, summary.json) exactly as if it had run
alone, and ``GROUP/group.json`` names the members. ``--set``/``--sweep`` apply to the members
that have the key (``ALGO:KEY=...`` to one member only); ``--resume GROUP`` resumes them all.
On the CPU a member's numbers are bit-identical to its single-algorithm run (tests/test_group.py).
"""

from __future__ import annotations

import datetime
import json
import math
import os
import sys
import time

import jax
import numpy as np

from jsrl import provenance
from jsrl.agents.base import Spec
from jsrl.config import ALGOS, ConfigError, RunConfig, build_config, dump, settable_keys
from jsrl.train import blocks as chunk_blocks
from jsrl.train import checkpoint as ckpt
from jsrl.train import hosts, sharding
from jsrl.train import runner as single
from jsrl.train.logging import MetricsWriter, Progress, write_atomically
from jsrl.train.loop import make_group_train
from jsrl.train.resume import load_run_config, restore, written_by_with_this_one

GROUP_FILE = "group.json"


def parse_algos(text: str) -> list[str]:
    """``a,b,c`` -> the member names, each known and given once."""
    algos = [a.strip() for a in text.split(",") if a.strip()]
    for a in algos:
        if a not in ALGOS:
            raise ConfigError(f"unknown algorithm {a!r}; choose from: {', '.join(sorted(ALGOS))}")
    repeated = sorted({a for a in algos if algos.count(a) > 1})
    if repeated:
        raise ConfigError(f"--algo: {', '.join(repeated)} given more than once")
    return algos


def _scoped(text: str, flag: str, algos: list[str]) -> tuple[str | None, str, str]:
    """``[ALGO:]KEY=VALUE`` -> (algo or None, key, value text)."""
    if "=" not in text:
        raise ConfigError(f"{flag} expects key=value, got {text!r}")
    key, value = text.split("=", 1)
    algo, _, key = key.strip().rpartition(":")
    if algo and algo not in algos:
        raise ConfigError(f"{flag} {text}: {algo} is not a member of the group ({', '.join(algos)})")
    return algo or None, key.strip(), value


def build_group_configs(algos: list[str], env: str, seeds: int, sets: list[str], sweeps: list[str],
                        env_names: tuple[str, ...] = (), **overrides) -> list[RunConfig]:
    """One RunConfig per member. A ``--set``/``--sweep`` key goes to the members that have it
    (net, loop and options keys: to all); one no member has is refused. The members share the
    env, loop and options (one program), so those keys cannot be given to one member."""
    if overrides.get("arm"):
        raise ConfigError("--arm trains one algorithm: give --algo one name")
    per = {a: {"sets": [], "sweeps": []} for a in algos}
    for flag, field, texts in (("--set", "sets", sets), ("--sweep", "sweeps", sweeps)):
        for text in texts:
            algo, key, value = _scoped(text, flag, algos)
            targets = [algo] if algo else [a for a in algos if key in settable_keys(a)]
            if not targets:
                raise ConfigError(f"{flag} {key}: no algorithm of the group ({', '.join(algos)}) has this setting")
            if algo and settable_keys(algo).get(key) in ("loop", "options"):
                raise ConfigError(f"{flag} {text}: {key} is shared by the whole group (one program); give it unscoped")
            for a in targets:
                per[a][field].append(f"{key}={value}")
    cfgs = [build_config(a, env, seeds, per[a]["sets"], per[a]["sweeps"], env_names=env_names, **overrides)
            for a in algos]
    for c in cfgs[1:]:  # unscoped loop/options keys reach every member, so this holds
        assert c.loop == cfgs[0].loop and c.options == cfgs[0].options, (c.algo, cfgs[0].algo)
    return cfgs


def is_group_dir(path: str) -> bool:
    return os.path.isfile(os.path.join(path, GROUP_FILE))


def load_group(group_dir: str) -> list[RunConfig]:
    """The members' RunConfigs of a group directory, each checked as ``--resume`` checks a run."""
    try:
        with open(os.path.join(group_dir, GROUP_FILE)) as f:
            members = json.load(f)["members"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as e:
        raise ConfigError(f"--resume {group_dir}: {GROUP_FILE} is corrupt ({type(e).__name__}: {e})") from None
    return [load_run_config(os.path.join(group_dir, a)) for a in members]


def default_group_dir(env: str) -> str:
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    return os.path.join("runs", env, f"group-{stamp}")


class _Member:
    """One algorithm of the group: its config, trainer, runs and host-side files."""

    def __init__(self, cfg: RunConfig, trainer, run_dir: str):
        self.cfg, self.trainer, self.run_dir = cfg, trainer, run_dir
        self.runs = single.run_table(cfg)
        self.hp = single.batched_hparams(cfg, self.runs)
        self.keys = single.run_keys(self.runs)
        self.ckpt_dir = os.path.join(run_dir, "checkpoints")
        self.last_train = self.last_eval = None


def run_group(cfgs: list[RunConfig], group_dir: str | None = None, resume: bool = False, stream=None,
              devices: int | None = None, result=None) -> int:
    """Train every member of the group; exit codes as :func:`jsrl.train.runner.run`. The group
    directory is the one line written to ``result`` once every member is complete."""
    stream = stream or sys.stderr
    result = result or sys.stdout
    provenance.version_info()
    if hosts.several() or (devices or 1) > 1:
        raise ConfigError("a group of algorithms runs on one device of one process for now: drop --devices/"
                          "--distributed, or train the algorithms one at a time")
    placement = sharding.RunSharding(sharding.select_devices(1))
    loop, options, env_name = cfgs[0].loop, cfgs[0].options, cfgs[0].env
    group_dir = group_dir or default_group_dir(env_name)
    dirs = [os.path.join(group_dir, c.algo) for c in cfgs]
    if not resume and any(os.path.exists(os.path.join(d, f)) for d in dirs for f in ("metrics.csv", "checkpoints")):
        raise ConfigError(f"{group_dir} already holds a group: continue it with --resume {group_dir}, "
                          "or choose another --out")
    if resume and all(single._finished(d, loop) for d in dirs):
        print(f"{group_dir} is a finished group: nothing to resume, nothing changed", file=stream)
        print(group_dir, file=result)
        return 0
    env = single.build_env(env_name, options.backend, options.episode_length, options)
    agents = [ALGOS[c.algo][0](c.net, Spec(env.observation_size, env.action_size)) for c in cfgs]
    group = make_group_train(env, agents, loop)
    members = [_Member(c, tr, d) for c, tr, d in zip(cfgs, group.members, dirs)]
    if not resume:
        try:
            for m in members:
                os.makedirs(m.run_dir, exist_ok=True)
                write_atomically(os.path.join(m.run_dir, "config.json"), dump(m.cfg))
            write_atomically(os.path.join(group_dir, GROUP_FILE),
                             json.dumps({"env": env_name, "members": [c.algo for c in cfgs]}, indent=2))
        except OSError as e:
            raise ConfigError(f"cannot write the group directory {group_dir}: {e.strerror or e}") from None
    try:
        return _train_group(group, members, placement, group_dir, resume, stream, result)
    except KeyboardInterrupt:  # during the first compile, before the chunk loop's handler
        stream.write(f"\ninterrupted before training began; {_drop_if_only_configs(group_dir, cfgs, resume)}\n")
        return single.EXIT_INTERRUPTED


def _drop_if_only_configs(group_dir: str, cfgs, resume: bool) -> str:
    """A new group directory that holds only its group.json and the members' config.json is removed."""
    try:
        members = [c.algo for c in cfgs]
        if (not resume and sorted(os.listdir(group_dir)) == sorted(members + [GROUP_FILE])
                and all(os.listdir(os.path.join(group_dir, a)) == ["config.json"] for a in members)):
            for a in members:
                os.remove(os.path.join(group_dir, a, "config.json"))
                os.rmdir(os.path.join(group_dir, a))
            os.remove(os.path.join(group_dir, GROUP_FILE))
            os.rmdir(group_dir)
            return f"removed {group_dir}, which held only its configs"
    except OSError:
        pass
    return f"continue from the last checkpoints, if any, with --resume {group_dir}"


def _restore_all(members, stream) -> tuple[list, int, list]:
    """Every member's state at the latest step all of them hold (a kill between two members'
    saves leaves one a checkpoint ahead; each keeps the one before too)."""
    listed = [set(ckpt.listed_steps(m.ckpt_dir)) for m in members]
    common = set.intersection(*listed)
    if not common:
        raise ConfigError("--resume: the members hold no checkpoint at a common env step "
                          f"({'; '.join(f'{m.cfg.algo}: {sorted(s)}' for m, s in zip(members, listed))})")
    step = max(common)
    states, histories, chunk = [], [], None
    for m in members:
        template = jax.eval_shape(jax.vmap(m.trainer.init), m.keys, m.hp)
        state, meta, _ = restore(m.ckpt_dir, m.run_dir, template, m.hp, m.cfg.algo, stream, step=step)
        states.append(state)
        histories.append(written_by_with_this_one(meta.get("written_by"), stream))
        chunk = int(meta["chunk"])
    return states, chunk, histories


def _train_group(group, members, placement, group_dir, resume, stream, result) -> int:
    loop, options = group.cfg, members[0].cfg.options
    batched = placement.batched
    eval_alls = [jax.jit(jax.vmap(m.trainer.evaluate), out_shardings=placement.replicated) for m in members]
    blocker = chunk_blocks.BlockRunner(group.blocks, loop.chunk_iters, loop.warmup_iters, batched,
                                       placement.replicated)
    writers = [MetricsWriter(m.run_dir, m.runs) for m in members]
    t_compile = time.time()
    start_chunk = 0
    histories = [[provenance.version_info()] for _ in members]
    n_runs = sum(len(m.runs) for m in members)
    label = f"{members[0].cfg.env}/{','.join(m.cfg.algo for m in members)} x{n_runs}"
    midchunk = None
    if resume:
        states, start_chunk, histories = _restore_all(members, stream)
        states = tuple(placement.put(s) for s in states)
        for w in writers:
            w.truncate_after(start_chunk * loop.chunk_steps)
        print(f"resumed the group from its checkpoints at {start_chunk * loop.chunk_steps:,} env steps", file=stream)
        midchunk = _read_midchunks(group, members, start_chunk, placement, stream)
    else:
        Progress(label, 1, 0, stream).note("compiling…")
        states = tuple(jax.jit(jax.vmap(m.trainer.init), out_shardings=batched)(placement.put(m.keys),
                                                                                 placement.put(m.hp))
                       for m in members)
    for m in members:  # steps past the resumed one: written from the same state and keys before
        m.held = {s for s in ckpt.listed_steps(m.ckpt_dir) if s > start_chunk * loop.chunk_steps} if resume else set()
    checkpointers = [ckpt.Checkpointer(m.ckpt_dir) for m in members]
    progress = Progress(label, loop.run_steps, start_chunk * loop.chunk_steps, stream,
                        warmup_steps=loop.warmup_iters * loop.num_envs)
    stop = single._GracefulStop(stream, single._GracefulStop.FINISH_BLOCK.format(blocker.target_s)
                                if math.isfinite(blocker.target_s) else single._GracefulStop.FINISH)
    compile_s, status, c = None, 0, start_chunk
    try:
        for c in range(start_chunk, loop.num_chunks):
            t_chunk = time.time()
            if midchunk is not None:
                (tss, sums), pos = midchunk
                midchunk = None
            else:
                (tss, sums), pos = blocker.start(states), 0
            tss, sums, pos = blocker.run(tss, sums, c * loop.chunk_iters, pos,
                                         on_block=single._block_reporter(progress, loop, c),
                                         should_stop=lambda: stop.requested)
            if pos < loop.chunk_iters:  # stopped at a block boundary: every member's chunk so far
                status = _save_midchunks(members, tss, sums, c, pos, loop, histories, group_dir, stream)
                break
            new_states, metrics = tss, blocker.end(tss, sums)
            metrics = [jax.device_get(x) for x in metrics]
            if compile_s is None:
                compile_s = time.time() - t_compile
            bad = [(m, b) for m, x in zip(members, metrics) for b in single._nonfinite_losses(x)]
            if bad:
                m, (name, r) = bad[0]
                stream.write(f"\nerror: non-finite {name} in {m.cfg.algo} run {r} (seed {m.runs[r]['seed']}) "
                             f"during env steps {c * loop.chunk_steps:,}-{(c + 1) * loop.chunk_steps:,}; stopping "
                             f"(the group's checkpoints are in {group_dir}/<algo>/checkpoints)\n")
                status = single.EXIT_NONFINITE
                break
            states = new_states
            steps, prev = (c + 1) * loop.chunk_steps, c * loop.chunk_steps
            final = c + 1 == loop.num_chunks
            evals = [None] * len(members)
            if final or single._crossed(prev, steps, options.eval_every):
                evals = [jax.device_get(ev(s, jax.vmap(lambda k: jax.random.fold_in(k, c))(m.keys)))
                         for ev, s, m in zip(eval_alls, states, members)]
            extra = {"chunk_steps_per_s": loop.chunk_steps / (time.time() - t_chunk)}
            try:
                for w, x, e in zip(writers, metrics, evals):
                    w.write(steps, {**x, **(e or {})}, extra)
            except OSError as e:
                stream.write(f"\nerror: could not write the metrics at {steps:,} env steps in {group_dir}: "
                             f"{type(e).__name__}: {e}; continue from the last checkpoints with --resume {group_dir}\n")
                status = single.EXIT_CHECKPOINT
                break
            merged = {k: np.concatenate([np.asarray(x[k]) for x in metrics]) for k in ("episode_return", "violation_rate")}
            merged_eval = None if evals[0] is None else {
                k: np.concatenate([np.asarray(e[k]) for e in evals]) for k in ("eval_return", "eval_violation_rate")}
            progress.update(steps, merged, merged_eval, timed=False)
            for m, x, e in zip(members, metrics, evals):
                m.last_train, m.last_eval = x, (e if e is not None else m.last_eval)
            if final or stop.requested or single._crossed(prev, steps, options.checkpoint_every):
                try:
                    for cp, s, m, h in zip(checkpointers, states, members, histories):
                        if steps in m.held:  # a member that was a checkpoint ahead already holds this chunk
                            continue
                        cp.save(steps, s, {"chunk": c + 1, "env_steps": steps, "runs": len(m.runs),
                                           "padded_runs": len(m.runs), "hparam_keys": sorted(m.hp), "written_by": h})
                except Exception as e:
                    stream.write(f"\nerror: could not write the checkpoints at {steps:,} env steps in {group_dir}: "
                                 f"{type(e).__name__}: {e}\n")
                    status = single.EXIT_CHECKPOINT
                    break
                for m in members:
                    chunk_blocks.drop_midchunk(m.run_dir)
            if stop.requested and not final:
                stream.write(f"\nstopped: checkpoints at {steps:,} env steps; continue with --resume {group_dir}\n")
                status = single.EXIT_INTERRUPTED
                break
    except KeyboardInterrupt:  # a second Ctrl-C: abort now; the state in flight was donated
        stream.write(f"\naborted during chunk {c}; continue from the last checkpoints with --resume {group_dir}\n")
        status = single.EXIT_INTERRUPTED
    finally:
        stop.restore()
        progress.close()
        for w in writers:
            w.close()
        for cp in checkpointers:
            cp.close()
    if status == 0:
        for m, h in zip(members, histories):
            if m.last_train is None:  # the last checkpoints were written, not every summary
                m.last_train = m.last_eval = single._final_metrics(m.run_dir, m.runs, loop.run_steps)
            _write_summary(m, h, time.time() - t_compile, compile_s, loop.run_steps, stream)
        stream.write(f"group directory: {group_dir}\n")
        print(group_dir, file=result, flush=True)
    return status


def _meta(m: _Member, chunks_done: int, steps: int, history: list) -> dict:
    return {"chunk": chunks_done, "env_steps": steps, "runs": len(m.runs), "padded_runs": len(m.runs),
            "hparam_keys": sorted(m.hp), "written_by": history}


def _save_midchunks(members, tss, sums, c, pos, loop, histories, group_dir, stream) -> int:
    """A stop at a block boundary: each member's chunk so far (jsrl.train.blocks)."""
    steps = c * loop.chunk_steps + pos * loop.num_envs
    try:
        for m, ts, s, h in zip(members, tss, sums, histories):
            chunk_blocks.save_midchunk(m.run_dir, steps, ts, s, {**_meta(m, c, steps, h), "iters_done": pos})
    except Exception as e:
        stream.write(f"\nerror: could not write the mid-chunk checkpoints at {steps:,} env steps in {group_dir}: "
                     f"{type(e).__name__}: {e}; continue from the last checkpoints with --resume {group_dir}\n")
        return single.EXIT_CHECKPOINT
    stream.write(f"\nstopped: checkpoints at {steps:,} env steps (mid-chunk); continue with --resume {group_dir}\n")
    return single.EXIT_INTERRUPTED


def _read_midchunks(group, members, start_chunk, placement, stream):
    """Every member's mid-chunk checkpoint of the chunk after ``start_chunk`` chunks, at one position;
    else None (the chunk restarts from its checkpoints)."""
    templates = tuple(jax.eval_shape(jax.vmap(m.trainer.init), m.keys, m.hp) for m in members)
    sums_templates = jax.eval_shape(lambda ts: group.blocks.start(ts)[1], templates)
    found = [chunk_blocks.read_midchunk(m.run_dir, start_chunk, t, st, sorted(m.hp), stream)
             for m, t, st in zip(members, templates, sums_templates)]
    if any(f is None for f in found) or len({f[1] for f in found}) != 1:
        return None
    tss = tuple(placement.put(f[0][0]) for f in found)
    sums = tuple(placement.put(f[0][1]) for f in found)
    return (tss, sums), found[0][1]


def _write_summary(m: _Member, written_by: list, wall_s: float, compile_s, total: int, stream) -> None:
    summary = single.summarize(m.cfg, m.runs, m.last_train, m.last_eval)
    summary.update(wall_s=wall_s, first_chunk_s_incl_compile=compile_s, env_steps_per_run=total,
                   written_by=written_by)
    write_atomically(os.path.join(m.run_dir, "summary.json"),
                     json.dumps(summary, indent=2, default=lambda x: None if isinstance(x, float) and math.isnan(x) else x))
    for g, agg in summary["aggregate"].items():
        r, v = agg["final_eval_return"], agg["final_eval_violation_rate"]
        head = m.cfg.algo + ("" if g == "all" else f" {g}")
        stream.write(f"{head}: eval return {r['mean']:.2f} ± {r['std']:.2f}, eval violation rate "
                     f"{v['mean']:.3f} ± {v['std']:.3f} over {r['n']} seeds\n")
