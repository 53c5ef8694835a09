"""Helpers shared by test modules (importable because pytest puts tests/ on sys.path)."""

import jax

from jsrl.run import main as run_main


def _train(trainer, init, chunk, *init_args):
    """Jit ``init`` and ``chunk`` and run every chunk of the run: (final state, per-chunk metrics)."""
    state = jax.jit(init)(*init_args)
    chunk = jax.jit(chunk)
    history = []
    for c in range(trainer.cfg.num_chunks):
        state, m = chunk(state, c * trainer.cfg.chunk_iters)
        history.append(jax.device_get(m))
    return state, history


def train_single_run(trainer, key, hp):
    """Init one run and call its jitted chunk for the whole run: (final state, per-chunk metrics)."""
    return _train(trainer, trainer.init, trainer.chunk, key, hp)


def train_vmapped_runs(trainer, keys, hp):
    """Init len(keys) runs (``hp`` leaves carry the run axis) and call the jitted ``chunk_many`` for
    the whole run: (final state, per-chunk metrics)."""
    return _train(trainer, jax.vmap(trainer.init), trainer.chunk_many, keys, hp)


def constructible(backends):
    """``backends`` less ``warp`` where warp-lang is absent (tests/test_warp.py tests that refusal)."""
    from jsrl.envs import warp_physics

    return tuple(b for b in backends if b != "warp" or warp_physics.warp_installed())


def run_cli(capsys, argv):
    """(exit code, stderr lines, stdout) of ``python -m jsrl.run ARGV``, in this process."""
    try:
        code = run_main(argv)
    except SystemExit as e:
        code = e.code
    captured = capsys.readouterr()
    return code, captured.err.strip().splitlines(), captured.out
