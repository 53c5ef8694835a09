"""``make_train(env, agent, cfg)``: the whole training run as pure functions.

An iteration steps each env once, stores the transitions by the agent's routing rule,
auto-resets finished episodes and runs ``updates_per_iter`` updates; a chunk is ``lax.scan``
over iterations, called repeatedly by the host loop, which does all IO between chunks. Warm-up
and auto-reset are real branches (``branchless=True`` selects instead, with the same results).
Why, and what it costs on a GPU: docs/architecture.md.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jsrl import run_length
from jsrl.agents.base import Agent, Spec
from jsrl.envs.core import SafeEnv, State, terminated
from jsrl.train import progress
from jsrl.agents.replay import Buffers, ring_add, ring_init

tmap = jax.tree_util.tree_map


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    """Static settings of the training loop (they fix array shapes)."""

    total_steps: int = 1_000_000  # env steps per run (all of a run's envs together)
    num_envs: int = 1  # parallel envs per run (thesis setting: 1)
    updates_per_iter: int = 1  # gradient updates per iteration (thesis: 1 per env step)
    warmup_steps: int = 10_000  # random-action env steps before the first update
    buffer_size: int = 1_000_000  # capacity of D (Table 4.2: 1e6)
    safety_buffer_size: int = 100_000  # capacity of D_c
    initial_buffer_size: int = 10_000  # capacity of D_0
    initial_fill: int = 64  # random resets put in D_0 before training (Alg. 1 line 2)
    chunk_steps: int = 10_000  # env steps per compiled chunk (IO happens between chunks)
    eval_episodes: int = 5  # deterministic-policy episodes per evaluation
    unroll: int = 1  # iterations unrolled per scan step (fewer loop trips on GPU; same results)
    branchless: bool = False  # select, not lax.cond, for auto-reset and warm-up (same results: docs/architecture.md)
    reset_pool: int = 0  # > 0: finished envs restart from this many resets drawn at each chunk's start, in turn (docs/architecture.md)

    def validate(self) -> None:
        for name in ("total_steps", "num_envs", "updates_per_iter", "chunk_steps", "buffer_size",
                     "safety_buffer_size", "initial_buffer_size", "initial_fill", "eval_episodes", "unroll"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("warmup_steps", "reset_pool"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        # Each iteration writes up to num_envs rows into D, D_c and D_0 at once (ring_add).
        for name in ("buffer_size", "safety_buffer_size", "initial_buffer_size"):
            if getattr(self, name) < self.num_envs:
                raise ValueError(f"{name} ({getattr(self, name)}) must be >= num_envs ({self.num_envs}): "
                                 "each iteration adds one row per env")
        if self.initial_fill > self.initial_buffer_size:
            raise ValueError(f"initial_fill ({self.initial_fill}) must be <= initial_buffer_size "
                             f"({self.initial_buffer_size})")
        if self.chunk_steps % self.num_envs:
            raise ValueError(f"chunk_steps ({self.chunk_steps}) must be a multiple of num_envs ({self.num_envs})")

    @property
    def chunk_iters(self) -> int:
        return self.chunk_steps // self.num_envs

    @property
    def num_chunks(self) -> int:
        return run_length.num_chunks(self.total_steps, self.chunk_steps)

    @property
    def run_steps(self) -> int:
        """Env steps a run takes: total_steps rounded up to whole chunks."""
        return run_length.run_steps(self.total_steps, self.chunk_steps)

    @property
    def warmup_iters(self) -> int:
        """Iterations of random actions: the first update runs at iteration ``warmup_iters``."""
        return run_length.warmup_iters(self.warmup_steps, self.num_envs)

    @property
    def total_updates(self) -> int:
        """Agent updates a run makes: ``updates_per_iter`` in each iteration after the warm-up."""
        return run_length.total_updates(self.total_steps, self.chunk_steps, self.num_envs, self.warmup_steps,
                                        self.updates_per_iter)


class EpisodeStats(NamedTuple):
    """Running per-env episode accumulators and per-run totals."""

    ret: jax.Array  # (num_envs,) return of the current episode
    length: jax.Array  # (num_envs,)
    episodes: jax.Array  # completed episodes, whole run
    violations: jax.Array  # episodes with a violation (with terminate_on_violation 1: that ended by one), whole run
    cost: jax.Array = None  # (num_envs,) summed cost of the current episode; None in on-policy runs


class TrainState(NamedTuple):
    agent: object
    env: State
    buffers: Buffers
    stats: EpisodeStats
    key: jax.Array
    reset_pool: State = None  # LoopConfig.reset_pool > 0: the chunk's resets (a leading pool axis)
    pool_next: jax.Array = None  # with a pool: how many of its resets this chunk has used


class Trainer(NamedTuple):
    """Pure pieces of a run. ``init``/``chunk``/``evaluate`` act on ONE run (vmap them over
    runs); ``chunk_many`` takes a leading run axis and is what the host loop jits."""

    init: object  # (key, hp) -> TrainState
    chunk: object  # (TrainState, t0) -> (TrainState, metrics); t0 = first iteration index (not env steps)
    chunk_many: object  # the same for a leading run axis; resets only when some run needs one
    evaluate: object  # (TrainState, key) -> {"eval_return", "eval_violation_rate", "eval_episode_cost", ...}
    train: object  # (key, hp) -> (TrainState, per-chunk metrics): the whole run, pure
    cfg: LoopConfig
    env: SafeEnv  # what it was built from, so tools can time or probe the parts alone
    agent: Agent
    blocks: object = None  # ChunkBlocks of chunk_many (None: the chunk runs only whole)


class ChunkBlocks(NamedTuple):
    """``chunk_many`` in pieces, so the host can run a chunk as several shorter programs:
    ``end(*block(*start(ts), t0, iters))`` over blocks that tile the chunk's iterations gives
    ``chunk_many(ts, t0)`` bit for bit (the running sums are carried between blocks, and the
    chunk's summary row is computed once, at its end). ``iters`` is static."""

    start: object  # ts -> (ts, sums): a physical env's restart and the chunk's zero sums
    block: object  # (ts, sums, t0, iters) -> (ts, sums): iterations t0 .. t0 + iters - 1
    end: object  # (ts, sums) -> metrics: the chunk's summary row

def _transition_example(env: SafeEnv, agent: Agent, agent_state, obs):
    action, extras = agent.act(agent_state, obs[None], jax.random.PRNGKey(0), False)
    if agent.annotate is not None:
        extras = agent.annotate(agent_state, obs[None], action)
    zero = jnp.zeros(())
    return {
        "obs": obs,
        "action": jnp.zeros((env.action_size,)),
        "reward": zero,
        "cost": zero,
        "next_obs": obs,
        "terminated": zero,
        "extras": tmap(lambda x: x[0], extras),
    }


class GroupTrainer(NamedTuple):
    """Several algorithms' runs on one env in one program (:func:`make_group_train`).
    ``chunk_many`` takes and returns a tuple of member states (each with its own run axis)
    and a tuple of their metrics; ``members`` are each member's own :class:`Trainer`."""

    members: tuple  # one Trainer per agent, in order
    chunk_many: object  # (tuple of TrainState, t0) -> (tuple of TrainState, tuple of metrics)
    cfg: LoopConfig
    env: SafeEnv
    blocks: object = None  # ChunkBlocks of chunk_many (on tuples of member states)


def empty_buffers(env: SafeEnv, agent: Agent, cfg: LoopConfig, agent_state) -> Buffers:
    """One run's empty replay buffers for ``agent`` on ``env``: D (``buffer_size`` rows, at most the
    run's length), D_c (``safety_buffer_size``) and D_0 (``initial_buffer_size`` observations), each
    row shaped like one transition (with the agent's ``extras``). ``agent_state``: ``agent.init``'s."""
    obs = jnp.zeros((env.observation_size,))
    example = _transition_example(env, agent, agent_state, obs)
    return Buffers(main=ring_init(example, min(cfg.buffer_size, cfg.run_steps)),
                   safety=ring_init(example, cfg.safety_buffer_size),
                   initial=ring_init(example["obs"], cfg.initial_buffer_size))


def make_train(env: SafeEnv, agent: Agent, cfg: LoopConfig) -> Trainer:
    """The pure training loop of ``agent`` on ``env`` (a :class:`Trainer`).

    ``trainer.init(key, hp)`` builds one run's :class:`TrainState` (``hp``: the agent's
    hyperparameter dict, e.g. ``agent.hparams``); ``trainer.chunk(state, t0)`` runs
    ``cfg.chunk_iters`` iterations from iteration index ``t0`` (iterations, not env steps: chunk
    ``c`` starts at ``c * cfg.chunk_iters``) and returns the chunk's metrics; ``trainer.evaluate``
    scores the deterministic policy; ``trainer.train(key, hp)`` is the whole run as one pure
    function. ``chunk_many`` and ``blocks`` act on a leading run axis (what ``jsrl.run`` jits).
    It is the group of one member (:func:`make_group_train`): one code path for both."""
    return make_group_train(env, (agent,), cfg).members[0]


def _concat(trees):
    return tmap(lambda *xs: jnp.concatenate(xs, axis=0), *trees)


def _split(tree, sizes):
    """Undo :func:`_concat`: one tree per member, ``sizes[i]`` rows each."""
    bounds = [sum(sizes[:i]) for i in range(len(sizes) + 1)]
    return tuple(tmap(lambda x: x[a:b], tree) for a, b in zip(bounds[:-1], bounds[1:]))


def terminate_flag(agent_state):
    """A run's ``terminate_on_violation`` leaf, traced (1, the hard constraint, for an agent without it)."""
    hp = getattr(agent_state, "hp", None)
    if isinstance(hp, dict) and "terminate_on_violation" in hp:
        return hp["terminate_on_violation"]
    return jnp.ones(())


def _runs(ts) -> int:
    return jax.tree_util.tree_leaves(ts)[0].shape[0]


def make_group_train(env: SafeEnv, agents, cfg: LoopConfig) -> GroupTrainer:
    """The training loop of every agent in ``agents`` on ``env``, as one program: each
    iteration steps every run of every member in ONE batched env step (and one batched reset),
    while each member acts and updates vmapped over its own runs. A run's keys and per-run
    shapes are those of the member's program alone."""
    cfg.validate()
    # A physical task (jsrl.envs.kinova.real_arm): its reset moves hardware, and its state lives
    # outside the train state, so it is reset only when needed, and at the start of every chunk.
    # So does a wrapped Gymnasium env's (state_on_host: jsrl.envs.gym).
    task = getattr(env, "task", None)
    physical = bool(getattr(task, "physical", False) or getattr(task, "state_on_host", False))
    if physical and cfg.branchless:
        raise ValueError(f"{env.name or 'this env'} drives hardware: branchless=True would reset it (a move home) "
                         "on every iteration; use the default branching loop")
    if physical and cfg.reset_pool:
        raise ValueError(f"{env.name or 'this env'} drives hardware or keeps its state on the host: its resets "
                         "cannot be drawn ahead (reset_pool must be 0)")
    if physical and len(agents) > 1:
        raise ValueError("a physical env trains one algorithm at a time")
    n = cfg.num_envs
    v_reset = jax.vmap(env.reset)
    v_step = jax.vmap(env.step, in_axes=(0, 0, None))  # one terminate_on_violation for a run's envs
    members = tuple(_member_pieces(env, agent, cfg, v_reset, v_step) for agent in agents)
    warmup_iters = cfg.warmup_iters

    def fresh_envs(k_reset):
        return v_reset(jax.random.split(k_reset, n))

    def pool_draw(tss):
        """Every member's runs' reset pools, drawn in ONE batched reset; each run's key advances."""
        split = [jax.vmap(jax.random.split)(ts.key) for ts in tss]
        pools = _split(jax.vmap(lambda k: v_reset(jax.random.split(k, cfg.reset_pool)))(
            _concat([k[:, 1] for k in split])), [_runs(ts) for ts in tss])
        return tuple(ts._replace(key=k[:, 0], reset_pool=p, pool_next=jnp.zeros_like(ts.pool_next))
                     for ts, k, p in zip(tss, split, pools))

    def from_pool(ts):
        """One run's ``n`` fresh states: its finished envs (in env order) take the pool's next
        unused draws, which wrap around only after all ``reset_pool`` of them were used."""
        done = (ts.env.done > 0).astype(jnp.int32)
        idx = (ts.pool_next + jnp.cumsum(done) - done) % cfg.reset_pool
        fresh = tmap(lambda x: x[idx], ts.reset_pool)
        return fresh, ts._replace(pool_next=ts.pool_next + jnp.sum(done))

    def reset_finished(tss, k_resets):
        """All members' runs at once: a reset costs about half an MJX step, so it is computed
        only on iterations where some episode of some run ended (an env that did not end keeps
        its state, so a run's numbers do not depend on the others). The predicate is
        unbatched, so this is a real branch, not a select. With a reset pool a reset is a gather."""
        def do(tss, k_resets):
            if cfg.reset_pool:  # the reset keys go unused: the pool's draws were made at chunk start
                fresh, tss = zip(*(jax.vmap(from_pool)(ts) for ts in tss))
            else:
                fresh = _split(jax.vmap(fresh_envs)(_concat(k_resets)), [_runs(k) for k in k_resets])
            return tuple(jax.vmap(m.apply_reset)(ts, f) for m, ts, f in zip(members, tss, fresh))

        if cfg.branchless:  # apply_reset only replaces finished envs (a select), so no branch is needed
            return do(tss, k_resets)
        some_done = jnp.any(jnp.stack([jnp.any(ts.env.done > 0) for ts in tss]))
        return jax.lax.cond(some_done, do, lambda s, k: s, tss, k_resets)

    def update_all(tss, t):
        """Every member's ``updates_per_iter`` updates after the warm-up. ``t`` is unbatched:
        one real branch for the whole group (warm-up skips the updates)."""
        split = [jax.vmap(jax.random.split)(ts.key) for ts in tss]
        args = tuple((ts.agent, ts.buffers, k[:, 1]) for ts, k in zip(tss, split))

        def do_update(args):
            out = []
            for m, (agent_state, buffers, k) in zip(members, args):
                s, metrics = jax.vmap(m.update_block)(agent_state, buffers, k)
                out.append((s, metrics, jnp.ones((_runs(k),))))
            return tuple(out)

        def skip(args):
            return tuple((agent_state, jax.vmap(m.zero_update_metrics)(agent_state, buffers, k), jnp.zeros((_runs(k),)))
                         for m, (agent_state, buffers, k) in zip(members, args))

        if cfg.branchless:
            new, old = do_update(args), skip(args)
            out = tmap(lambda a, b: jnp.where(t >= warmup_iters, a, b), new, old)
        else:
            out = jax.lax.cond(t >= warmup_iters, do_update, skip, args)
        tss = tuple(ts._replace(agent=s, key=k[:, 0]) for ts, (s, _, _), k in zip(tss, out, split))
        return tss, tuple(o[1] for o in out), tuple(o[2] for o in out)

    def iteration(carry, t):
        tss, sums = carry  # per member; every leaf has a leading run axis
        acted = [jax.vmap(m.act, in_axes=(0, None))(ts, t) for m, ts in zip(members, tss)]
        # ONE env step for every run of every member (the per-run numbers are those of a vmap).
        nxt = _concat([ts.env for ts in tss])
        flags = jnp.concatenate([jax.vmap(terminate_flag)(ts.agent) for ts in tss])
        nxt = _split(jax.vmap(v_step)(nxt, _concat([a[0] for a in acted]), flags), [_runs(ts) for ts in tss])
        stored = [jax.vmap(m.store)(ts, nx, a) for m, ts, nx, a in zip(members, tss, nxt, acted)]
        tss = reset_finished(tuple(s[0] for s in stored), tuple(a[2] for a in acted))
        tss, metrics, updated = update_all(tss, t)
        sums = tuple({
            **{k: s[k] + v for k, v in st[1].items()},
            "updates": s["updates"] + u,
            "update_metrics": tmap(jnp.add, s["update_metrics"], m),
        } for s, st, u, m in zip(sums, stored, updated, metrics))
        return (tss, sums), None

    def chunk_start(tss):
        """A chunk's first step: a physical env starts it from a reset (see make_group_train), a
        reset pool is drawn anew; every member's running sums start at zero."""
        tss = tuple(tss)
        if physical:
            tss = tuple(m.restart_episodes(ts) for m, ts in zip(members, tss))
        if cfg.reset_pool:  # each chunk restarts episodes from its own fresh draws
            tss = pool_draw(tss)
        return tss, tuple(m.zero_sums(ts) for m, ts in zip(members, tss))

    def chunk_block(tss, sums, t0, iters):
        """Iterations ``t0 .. t0 + iters - 1`` of a chunk, its running sums carried."""
        (tss, sums), _ = jax.lax.scan(iteration, (tuple(tss), tuple(sums)), t0 + jnp.arange(iters), unroll=cfg.unroll)
        return tss, sums

    def chunk_end(tss, sums):
        return tuple(jax.vmap(m.chunk_summary)(ts, s) for m, ts, s in zip(members, tss, sums))

    def chunk_many(tss, t0):
        """One chunk of every member's runs (what the CLI jits)."""
        tss, sums = chunk_block(*chunk_start(tss), t0, cfg.chunk_iters)
        return tss, chunk_end(tss, sums)

    group_blocks = ChunkBlocks(chunk_start, chunk_block, chunk_end)

    def member_trainer(i, m):
        alone = []  # this member's own group of one, built when first used

        def one_chunk_many(ts, t0):
            """One chunk of this member's runs alone; ``ts`` has a leading run axis."""
            if len(agents) == 1:
                tss, metrics = chunk_many((ts,), t0)
            else:
                alone.append(alone[0] if alone else make_group_train(env, (agents[i],), cfg))
                tss, metrics = alone[0].chunk_many((ts,), t0)
            return tss[0], metrics[0]

        def chunk(ts, t0):
            """One chunk of ONE run (no run axis)."""
            ts, metrics = one_chunk_many(tmap(lambda x: x[None], ts), t0)
            return tmap(lambda x: x[0], ts), tmap(lambda x: x[0], metrics)

        def train(key, hp):
            def body(ts, c):
                return chunk(ts, c * cfg.chunk_iters)

            return jax.lax.scan(body, m.init(key, hp), jnp.arange(cfg.num_chunks))

        blocks = None
        if len(agents) == 1:  # the group's pieces on a tuple of one state
            first = lambda pair: (pair[0][0], pair[1][0])  # noqa: E731
            blocks = ChunkBlocks(lambda ts: first(chunk_start((ts,))),
                                 lambda ts, sums, t0, iters: first(chunk_block((ts,), (sums,), t0, iters)),
                                 lambda ts, sums: chunk_end((ts,), (sums,))[0])
        return Trainer(m.init, chunk, one_chunk_many, m.evaluate, train, cfg, env, agents[i], blocks)

    return GroupTrainer(tuple(member_trainer(i, m) for i, m in enumerate(members)), chunk_many, cfg, env,
                        group_blocks)


class _Member(NamedTuple):
    init: object
    act: object
    store: object
    apply_reset: object
    update_block: object
    zero_update_metrics: object
    zero_sums: object
    chunk_summary: object
    restart_episodes: object
    evaluate: object


def _member_pieces(env: SafeEnv, agent: Agent, cfg: LoopConfig, v_reset, v_step) -> _Member:
    """One agent's pure per-run pieces of an iteration (the env step between ``act`` and
    ``store`` is the group's)."""
    n = cfg.num_envs
    spec = Spec(env.observation_size, env.action_size)
    warmup_iters = cfg.warmup_iters
    # D never needs more rows than the run writes (run_steps: whole chunks, so it can exceed
    # total_steps); a smaller ring would overwrite the oldest rows although buffer_size holds them.
    main_cap = min(cfg.buffer_size, cfg.run_steps)

    def init(key, hp) -> TrainState:
        k_agent, k_env, k_fill, key = jax.random.split(key, 4)
        agent_state = agent.init(k_agent, spec, hp)
        env_state = v_reset(jax.random.split(k_env, n))
        example = _transition_example(env, agent, agent_state, env_state.obs[0])
        fill = v_reset(jax.random.split(k_fill, cfg.initial_fill)).obs
        buffers = Buffers(
            main=ring_init(example, main_cap),
            safety=ring_init(example, cfg.safety_buffer_size),
            # the random fill (Alg. 1 line 2), then the first episodes' own initial states; every
            # later episode's is added at its reset (apply_reset): D_0 holds every s_0 the run began
            # from, the most recent initial_buffer_size of them once the ring wraps
            initial=ring_add(ring_add(ring_init(example["obs"], cfg.initial_buffer_size), fill), env_state.obs),
        )
        zeros = jnp.zeros((n,))
        stats = EpisodeStats(zeros, zeros, jnp.zeros(()), jnp.zeros(()), zeros)
        # shapes only (zeros, no resets computed): every chunk draws its own pool (chunk_start)
        pool = tmap(lambda x: jnp.zeros(x.shape, x.dtype),
                    jax.eval_shape(lambda: v_reset(jax.random.split(k_fill, cfg.reset_pool)))) if cfg.reset_pool else None
        return TrainState(agent_state, env_state, buffers, stats, key, pool,
                          jnp.zeros((), jnp.int32) if cfg.reset_pool else None)

    def act(ts: TrainState, t):
        """One run's actions: ``(action, (extras, key), k_reset)``; random during the warm-up."""
        key, k_act, k_rand, k_reset = jax.random.split(ts.key, 4)
        obs = ts.env.obs
        policy_action, extras = agent.act(ts.agent, obs, k_act, False)
        random_action = jax.random.uniform(k_rand, policy_action.shape, minval=-1.0, maxval=1.0)
        action = jnp.where(t < warmup_iters, random_action, policy_action)
        if agent.annotate is not None:
            extras = agent.annotate(ts.agent, obs, action)
        if "proposed_action" in extras:  # a warm-up step's random action is its own proposal
            proposed = jnp.where(t < warmup_iters, random_action, extras["proposed_action"])
            extras = {**extras, "proposed_action": proposed}
        return action, (extras, key), k_reset

    def store(ts: TrainState, nxt: State, acted):
        """Store one run's transitions and episode stats; resets happen in :func:`apply_reset`."""
        action, (extras, key), _ = acted
        cost = nxt.info["cost"]
        transition = {
            "obs": ts.env.obs,
            "action": action,
            "reward": nxt.reward,
            "cost": cost,
            "next_obs": nxt.obs,
            "terminated": terminated(nxt),
            "extras": extras,
        }
        keep_main = agent.routing.keep_main(ts.agent, cost)
        buffers = ts.buffers._replace(
            main=ring_add(ts.buffers.main, transition, keep_main),
            safety=ring_add(ts.buffers.safety, transition, cost > 0),
        )
        ret = ts.stats.ret + nxt.reward
        length = ts.stats.length + 1
        episode_cost = ts.stats.cost + cost
        ended = (nxt.done > 0).astype(jnp.float32)
        step_stats = {
            "episodes": jnp.sum(ended),
            "return_sum": jnp.sum(ended * ret),
            "length_sum": jnp.sum(ended * length),
            # an episode with a cost step violated; with terminate_on_violation 1 its only one is its last
            "violations": jnp.sum(ended * jnp.minimum(episode_cost, 1.0)),
            "episode_cost_sum": jnp.sum(ended * episode_cost),
            "cost_steps": jnp.sum(cost),
        }
        stats = EpisodeStats(
            ret * (1 - ended),
            length * (1 - ended),
            ts.stats.episodes + step_stats["episodes"],
            ts.stats.violations + step_stats["violations"],
            episode_cost * (1 - ended),
        )
        return ts._replace(env=nxt, buffers=buffers, stats=stats, key=key), step_stats

    def apply_reset(ts: TrainState, fresh: State):
        """Replace one run's finished envs by ``fresh`` resets; their observations enter D_0."""
        done = ts.env.done > 0
        env_state = tmap(
            lambda a, b: jnp.where(done.reshape(done.shape + (1,) * (a.ndim - 1)), a, b), fresh, ts.env
        )
        initial = ring_add(ts.buffers.initial, fresh.obs, done)
        return ts._replace(env=env_state, buffers=ts.buffers._replace(initial=initial))

    def zero_update_metrics(agent_state, buffers, key):
        """Zeros shaped like :func:`update_block`'s metrics (traced only, never run)."""
        shapes = jax.eval_shape(lambda: update_block(agent_state, buffers, key)[1])
        return tmap(lambda x: jnp.zeros(x.shape, x.dtype), shapes)

    def update_block(agent_state, buffers, key):
        """``updates_per_iter`` updates; their metrics are averaged (a chunk's logged loss is
        then the mean over all of its updates, not over the last update of each iteration)."""
        def one(s, k):
            return agent.update(s, buffers, k)

        agent_state, ms = jax.lax.scan(one, agent_state, jax.random.split(key, cfg.updates_per_iter))
        return agent_state, tmap(lambda x: jnp.mean(x, axis=0), ms)

    def zero_sums(ts: TrainState):
        """A chunk's running sums for a leading run axis, all zero."""
        one = tmap(lambda x: x[0], ts)
        m_zero = zero_update_metrics(one.agent, one.buffers, one.key)
        runs = _runs(ts)
        zero = jnp.zeros((runs,))
        sums = {k: zero for k in ("episodes", "return_sum", "length_sum", "violations", "episode_cost_sum",
                                  "cost_steps")}
        sums["updates"] = zero
        sums["update_metrics"] = tmap(lambda x: jnp.broadcast_to(x, (runs,) + x.shape), m_zero)
        return sums

    def chunk_summary(ts: TrainState, sums):
        episodes = sums["episodes"]
        safe_div = lambda a, b: jnp.where(b > 0, a / jnp.maximum(b, 1), jnp.nan)
        return {
            "episodes": episodes,
            "episode_return": safe_div(sums["return_sum"], episodes),
            "episode_length": safe_div(sums["length_sum"], episodes),
            "violation_rate": safe_div(sums["violations"], episodes),
            "episode_cost": safe_div(sums["episode_cost_sum"], episodes),  # summed cost per finished episode
            "violations": sums["violations"],
            "cost_steps": sums["cost_steps"],
            "cum_violations": ts.stats.violations,
            "cum_episodes": ts.stats.episodes,
            "updates": sums["updates"],
            **{k: safe_div(v, sums["updates"]) for k, v in sums["update_metrics"].items()},
            **agent.scalars(ts.agent),
        }

    def restart_episodes(ts: TrainState):
        """Every env to a fresh reset, the unfinished episode's return and length dropped (no
        transition is stored: the last one stored had its real next state)."""
        keys = jax.vmap(jax.random.split)(ts.key)
        ts = ts._replace(key=keys[:, 0], env=ts.env.replace(done=jnp.ones_like(ts.env.done)),
                         stats=ts.stats._replace(ret=jnp.zeros_like(ts.stats.ret), length=jnp.zeros_like(ts.stats.length),
                                                 cost=jnp.zeros_like(ts.stats.cost)))
        fresh = jax.vmap(lambda k: v_reset(jax.random.split(k, n)))(keys[:, 1])
        return jax.vmap(apply_reset)(ts, fresh)

    def evaluate(ts: TrainState, key):
        """Deterministic-policy return, violation rate (the share of episodes with a cost step) and
        summed cost per episode over ``eval_episodes`` episodes; where the task has a progress
        coordinate, its net and gross forward progress (jsrl.train.progress)."""
        k_reset, k_act = jax.random.split(key)
        flag = terminate_flag(ts.agent)
        state0 = v_reset(jax.random.split(k_reset, cfg.eval_episodes))
        coordinate = getattr(getattr(env, "task", None), "progress", None)
        v_coordinate = jax.vmap(coordinate) if coordinate is not None else lambda s: jnp.zeros(s.done.shape)

        def step(carry, i):
            state, alive, ret, length, net, gross, cost = carry
            # A fresh key per step: a deterministic act may still draw (SQRL's candidate actions).
            action, _ = agent.act(ts.agent, state.obs, jax.random.fold_in(k_act, i), True)
            nxt = v_step(state, action, flag)
            # where, not a product: a finished episode keeps being stepped and its
            # physics may go non-finite, which must not leak into the sums.
            ret = ret + jnp.where(alive > 0, nxt.reward, 0.0)
            cost = cost + jnp.where(alive > 0, nxt.info["cost"], 0.0)
            length = length + alive
            net, gross = progress.accumulate(net, gross, v_coordinate(nxt) - v_coordinate(state), alive)
            alive = jnp.where(nxt.done > 0, 0.0, alive)
            return (nxt, alive, ret, length, net, gross, cost), None

        zeros = jnp.zeros((cfg.eval_episodes,))
        carry = (state0, jnp.ones_like(zeros), zeros, zeros, zeros, zeros, zeros)
        (_, _, ret, length, net, gross, cost), _ = jax.lax.scan(step, carry, jnp.arange(env.episode_length))
        out = {
            "eval_return": jnp.mean(ret),
            "eval_return_std": jnp.std(ret),
            "eval_violation_rate": jnp.mean(jnp.minimum(cost, 1.0)),  # episodes with a cost step (c ∈ {0, 1})
            "eval_episode_cost": jnp.mean(cost),
            "eval_length": jnp.mean(length),
        }
        if coordinate is not None:
            out.update(eval_progress_net=jnp.mean(net), eval_progress_gross=jnp.mean(gross))
        return out

    return _Member(init, act, store, apply_reset, update_block, zero_update_metrics, zero_sums, chunk_summary,
                   restart_episodes, evaluate)
