"""A chunk run as several shorter compiled blocks, so the host answers every ~30 s on any machine.

The blocks tile the chunk's iterations and carry its running sums (:class:`jsrl.train.loop.ChunkBlocks`),
so the results are bit-identical to one whole-chunk call. A block's length comes from a ladder of
divisors of the chunk, each dividing the one above (few distinct lengths, so few compiles), and is
the longest whose measured cost per iteration (warm-up and update iterations apart) fits
``JSRL_BLOCK_SECONDS`` (default 30; ``inf``: whole chunks). A phase is first timed on a short probe
block whose result is dropped (so the chunk's blocks keep one aligned length).
"""

from __future__ import annotations

import math
import os
import shutil
import time

import jax

from jsrl.train import checkpoint as ckpt

TARGET_S = 30.0


def target_seconds() -> float:
    """The wall time one block aims at (``JSRL_BLOCK_SECONDS``; 0: always the shortest block)."""
    try:
        return max(0.0, float(os.environ.get("JSRL_BLOCK_SECONDS", TARGET_S)))
    except ValueError:
        return TARGET_S


def ladder(chunk_iters: int) -> list[int]:
    """Block lengths, longest first: the chunk, then repeatedly divided by its smallest prime
    factor, so each length divides every longer one (a block boundary of a short length is one
    of every shorter length too)."""
    out, n = [chunk_iters], chunk_iters
    while n > 1:
        p = next(p for p in range(2, n + 1) if n % p == 0)
        n //= p
        out.append(n)
    return out


def probe_length(chunk_iters: int) -> int:
    """The block that measures a phase first: the shortest ladder length of at least 1% of the chunk."""
    return min(d for d in ladder(chunk_iters) if d * 100 >= chunk_iters)


class BlockRunner:
    """Runs chunks of ``blocks`` (a :class:`~jsrl.train.loop.ChunkBlocks` on run-batched states).

    ``jit_kwargs`` shard the state (``state_sharding``) and the metrics (``metrics_sharding``).
    Each length is compiled ahead of time, so :attr:`compiling` tells the host when a call compiles."""

    def __init__(self, blocks, chunk_iters: int, warmup_iters: int, state_sharding=None, metrics_sharding=None,
                 target_s: float | None = None):
        self.chunk_iters, self.warmup_iters = chunk_iters, warmup_iters
        self.target_s = target_seconds() if target_s is None else target_s
        self.lengths = ladder(chunk_iters)
        self.probe = probe_length(chunk_iters)
        self.per_iter = {"warmup": None, "update": None}  # seconds per iteration, as measured
        self._start = jax.jit(blocks.start, donate_argnums=0,
                              **({} if state_sharding is None else {"out_shardings": (state_sharding,) * 2}))
        self._block = jax.jit(blocks.block, static_argnums=3, donate_argnums=(0, 1),
                              **({} if state_sharding is None else {"out_shardings": (state_sharding,) * 2}))
        self._probe = jax.jit(blocks.block, static_argnums=3)  # no donation: its result is dropped
        self._probe_compiled = None
        self._end = jax.jit(blocks.end, **({} if metrics_sharding is None else {"out_shardings": metrics_sharding}))
        self._compiled = {}
        self.compile_s = 0.0

    def _phase_counts(self, t: int, iters: int) -> tuple[int, int]:
        warm = min(max(self.warmup_iters - t, 0), iters)
        return warm, iters - warm

    def choose(self, t0: int, pos: int) -> int:
        """The block length at iteration ``pos`` of the chunk that starts at global iteration ``t0``."""
        remaining = self.chunk_iters - pos
        fitting = [d for d in self.lengths if pos % d == 0 and d <= remaining]
        for d in fitting:  # longest first
            warm, upd = self._phase_counts(t0 + pos, d)
            est_w, est_u = self.per_iter["warmup"], self.per_iter["update"]
            if (warm and est_w is None) or (upd and est_u is None):
                if d <= self.probe:
                    return d
                continue
            if warm * (est_w or 0) + upd * (est_u or 0) <= self.target_s:
                return d
        return fitting[-1]

    def _measured(self, t: int, iters: int, seconds: float) -> None:
        warm, upd = self._phase_counts(t, iters)
        if not upd:
            self.per_iter["warmup"] = seconds / iters
        elif not warm:
            self.per_iter["update"] = seconds / iters
        elif self.per_iter["warmup"] is not None:
            self.per_iter["update"] = max(seconds - warm * self.per_iter["warmup"], 0.0) / upd

    def compiled_block(self, ts, sums, t0: int, iters: int):
        if iters not in self._compiled:
            t = time.time()
            self._compiled[iters] = self._block.lower(ts, sums, t0, iters).compile()
            self.compile_s += time.time() - t
        return self._compiled[iters]

    def needs_compile(self, iters: int) -> bool:
        return iters not in self._compiled

    def start(self, ts):
        return self._start(ts)

    def _calibrate(self, ts, sums, t: int, pos: int, chunk_t0: int, on_block) -> None:
        """Time each phase this chunk still needs and no block has measured, on the probe length."""
        needs = []
        if t < self.warmup_iters and self.per_iter["warmup"] is None:
            needs.append(("warmup", 0))  # iterations 0..probe-1 are warm-up ones where the warm-up is that long
        if chunk_t0 + self.chunk_iters > self.warmup_iters and self.per_iter["update"] is None:
            needs.append(("update", max(t, self.warmup_iters)))
        for phase, at in needs:
            if phase == "warmup" and self.warmup_iters < self.probe:
                continue  # too short to time apart: costed as updates (an over-estimate)
            if self._probe_compiled is None:
                if on_block is not None:
                    on_block(pos, self.probe, "compiling")
                began = time.time()
                self._probe_compiled = self._probe.lower(ts, sums, at, self.probe).compile()
                self.compile_s += time.time() - began
            began = time.time()
            jax.block_until_ready(self._probe_compiled(ts, sums, at))
            self.per_iter[phase] = (time.time() - began) / self.probe
        if self.per_iter["warmup"] is None and self.per_iter["update"] is not None:
            self.per_iter["warmup"] = self.per_iter["update"]

    def run(self, ts, sums, t0: int, pos: int, on_block=None, should_stop=None):
        """Continue the chunk from iteration ``pos`` (``sums`` its running sums there) to its end,
        or until ``should_stop()`` holds at a block boundary. ``on_block(pos, iters, phase)`` is called
        before each block (``phase``: "compiling", "warmup" or "update") and
        ``on_block(pos, None, seconds)`` after it. Returns ``(ts, sums, pos)``; ``pos`` is
        ``chunk_iters`` when the chunk is complete."""
        while pos < self.chunk_iters:
            if pos > 0 and should_stop is not None and should_stop():
                break
            t = t0 + pos
            if math.isinf(self.target_s):
                iters = next(d for d in self.lengths if pos % d == 0 and d <= self.chunk_iters - pos)
            else:
                self._calibrate(ts, sums, t, pos, t0, on_block)
                iters = self.choose(t0, pos)
            if on_block is not None and self.needs_compile(iters):
                on_block(pos, iters, "compiling")
            fn = self.compiled_block(ts, sums, t, iters)
            if on_block is not None:
                on_block(pos, iters, "update" if self._phase_counts(t, iters)[1] else "warmup")
            began = time.time()
            ts, sums = fn(ts, sums, t)
            jax.block_until_ready(sums)
            seconds = time.time() - began
            self._measured(t, iters, seconds)
            pos += iters
            if on_block is not None:
                on_block(pos, None, seconds)
        return ts, sums, pos

    def end(self, ts, sums):
        return self._end(ts, sums)

    def chunk(self, ts, t0: int):
        """One whole chunk: ``(ts, metrics)`` as ``chunk_many(ts, t0)``."""
        ts, sums = self.start(ts)
        ts, sums, _ = self.run(ts, sums, t0, 0)
        return ts, self.end(ts, sums)


PARTIAL_DIR = "checkpoints_midchunk"  # in the run directory; jsrl.run --resume reads it, nothing else does


def save_midchunk(run_dir: str, env_steps: int, ts, sums, meta: dict) -> str:
    """Checkpoint a chunk stopped at a block boundary: the train state, the chunk's running sums and
    (in ``meta``) its index and the iterations it has done. Returns the directory."""
    directory = os.path.join(run_dir, PARTIAL_DIR)
    cp = ckpt.Checkpointer(directory, max_to_keep=1)
    try:
        cp.save(env_steps, {"state": ts, "sums": sums}, meta)
    finally:
        cp.close()
    return directory


def read_midchunk(run_dir: str, chunks_done: int, template, sums_template, hparam_keys: list, stream):
    """``((state, sums), iterations done)`` of a mid-chunk checkpoint that continues the chunk after
    ``chunks_done`` chunks, or None (none there, another chunk's, or unreadable: said in one line).
    ``sums_template``: the running sums' shapes (``jax.eval_shape`` of ``ChunkBlocks.start``)."""
    directory = os.path.join(run_dir, PARTIAL_DIR)
    if ckpt.latest_step(directory) is None:
        return None
    try:
        _, meta = ckpt.read_meta(directory)
        if int(meta.get("chunk", -1)) != chunks_done or meta.get("hparam_keys") != hparam_keys:
            return None
        pair, meta, step = ckpt.restore(directory, {"state": template, "sums": sums_template})
    except Exception as e:  # noqa: BLE001 (a torn write: the chunk restarts from its own checkpoint)
        print(f"the mid-chunk checkpoint in {directory} cannot be read ({type(e).__name__}); "
              "resuming from the start of its chunk", file=stream)
        return None
    print(f"resuming mid-chunk at {step:,} env steps", file=stream)
    return (pair["state"], pair["sums"]), int(meta["iters_done"])


def drop_midchunk(run_dir: str) -> None:
    """A chunk checkpoint past it was written: the mid-chunk one is stale."""
    shutil.rmtree(os.path.join(run_dir, PARTIAL_DIR), ignore_errors=True)
