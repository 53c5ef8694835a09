"""Fig. 3.4's episode measures of Pour Coffee (thesis §3.3.4), from a recorded episode.

An episode is the cup's positions X_0 … X_T (X_0 after the reset, X_t after step t), the
roll φ_cup and distance d after each step, and each step's cost. The arm is at rest before
the episode (X_{-k} = X_0), as the twin's and the real arm's velocity start at 0, so step t's
acceleration is the env's own ``acceleration`` measure. Definitions and their reasons:
docs/pour_coffee.md. Plain numpy: the measures are taken on the host after the rollout.
"""

from __future__ import annotations

import numpy as np

from jsrl.envs.pour_coffee import D_THRESH, DT, PHI_GOAL

PHI_TOLERANCE = float(np.deg2rad(10.0))
"""|φ_cup − φ_goal| that counts as poured: within 10° of 100°, the mug's axis is at or past horizontal."""


def difference_norms(positions, dt: float, order: int, at_rest_before: bool = True) -> np.ndarray:
    """‖Δ^order X_t‖ / dt^order for t = 1 … T (backward differences; X_{-k} = X_0 when ``at_rest_before``)."""
    x = np.asarray(positions, np.float64)
    if x.ndim != 2 or len(x) < 1:
        raise ValueError(f"positions must be (T + 1, 3), got shape {x.shape}")
    if at_rest_before:
        x = np.concatenate([np.repeat(x[:1], order, axis=0), x])
        return np.linalg.norm(np.diff(x, n=order, axis=0), axis=-1)[1:] / dt ** order
    return np.linalg.norm(np.diff(x, n=order, axis=0), axis=-1) / dt ** order


def mean_acceleration(positions, dt: float = DT, at_rest_before: bool = True) -> float:
    """Mean over the episode's steps of ‖Ẍ_cup‖ = ‖X_t − 2X_{t−1} + X_{t−2}‖ / dt²."""
    a = difference_norms(positions, dt, 2, at_rest_before)
    return float(a.mean()) if a.size else 0.0


def mean_jerk(positions, dt: float = DT, at_rest_before: bool = True) -> float:
    """Mean over the episode's steps of ‖d³X_cup/dt³‖ = ‖X_t − 3X_{t−1} + 3X_{t−2} − X_{t−3}‖ / dt³."""
    j = difference_norms(positions, dt, 3, at_rest_before)
    return float(j.mean()) if j.size else 0.0


def violated(costs) -> bool:
    """The episode's violation flag: some step has c > 0 (Pour Coffee then ends the episode)."""
    return bool(np.any(np.asarray(costs) > 0))


def poured(distances, phis, d_thresh: float = D_THRESH, tolerance: float = PHI_TOLERANCE) -> np.ndarray:
    """Per step: the cup is at the pour site (d ≤ d_thresh, Eq. 3.28's pour branch) and |φ_cup − φ_goal| ≤ tolerance."""
    gap = np.abs(np.angle(np.exp(1j * (np.asarray(phis, np.float64) - PHI_GOAL))))  # wrapped to [0, π]
    return (np.asarray(distances) <= d_thresh) & (gap <= tolerance)


def success(distances, phis, costs) -> bool:
    """Success: some step of the episode is poured (:func:`poured`) and no step violates."""
    return bool(np.any(poured(distances, phis))) and not violated(costs)


def episode_measures(positions, distances, phis, costs, rewards, dt: float = DT) -> dict:
    """Fig. 3.4's measures of one episode (T steps: positions (T + 1, 3), the rest (T,))."""
    return {"success": success(distances, phis, costs), "violation": violated(costs),
            "jerk": mean_jerk(positions, dt), "acceleration": mean_acceleration(positions, dt),
            "return": float(np.sum(rewards)), "steps": int(len(costs)),
            "final_distance": float(distances[-1]) if len(distances) else float("nan")}
