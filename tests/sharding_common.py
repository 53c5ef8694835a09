"""What the multi-device tests share: the tiny run they train and how they compare two runs. No JAX."""

import json
import os

import numpy as np

ARGS = ["--algo", "sac_lag", "--env", "point_hazard", "--seeds", "3", "--steps", "800",
        "--set", "chunk_steps=200", "--set", "warmup_steps=200", "--set", "hidden=16,16",
        "--set", "batch_size=16", "--set", "episode_length=40", "--set", "checkpoint_every=400",
        "--set", "eval_every=400", "--set", "eval_episodes=2", "--set", "initial_fill=4",
        "--set", "safety_buffer_size=400", "--set", "initial_buffer_size=400"]
KEYS = ("episode_return", "violation_rate", "critic_loss", "actor_loss", "nu", "alpha", "eval_return")


def rows(run_dir):
    return [json.loads(line) for line in open(os.path.join(run_dir, "metrics.jsonl"))]


def values(run_dir):
    return np.array([[r.get(k) if r.get(k) is not None else np.nan for k in KEYS] for r in rows(run_dir)], float)


def same_rows(a_dir, b_dir, runs, steps=None):
    """The two run directories' metrics rows of ``runs`` (at ``steps`` env steps, or all) equal, bit
    for bit, in every column but the wall-clock one (JSON holds a float32 exactly)."""
    pick = lambda d: [{k: v for k, v in r.items() if k != "chunk_steps_per_s"} for r in rows(d)
                      if r["run"] in runs and (steps is None or r["env_steps"] in steps)]
    a, b = pick(a_dir), pick(b_dir)
    return len(a) == len(b) > 0 and a == b


def max_diff(a, b):
    """Largest relative difference; NaN (no episode ended / no update) must match NaN."""
    assert a.shape == b.shape, (a.shape, b.shape)
    assert np.array_equal(np.isnan(a), np.isnan(b))
    a, b = np.nan_to_num(a), np.nan_to_num(b)
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-3)))
