"""Registered algorithms that are another algorithm with one hyperparameter set: method names of sweeps.

A run of ``--algo BASE --sweep KEY=v1,v2`` whose value v is listed here *is* the named
algorithm (same compiled program, that leaf set to v), so tables and figures label it by
that name and pool it with the algorithm's own run directories. Kept free of imports so
the analysis CLIs can read it without loading JAX.
"""

from __future__ import annotations

# base algorithm -> swept hyperparameter -> value -> registered algorithm it equals
SWEEP_ALIASES: dict[str, dict[str, dict[float, str]]] = {
    # Meta SAC-Lag's ε objective weight (jsrl/agents/meta_sac_lag.py): 0 is Eq. 3.5, 1 is Eq. 3.9.
    # Its routing leaf: 0 is Algorithm 1 (D keeps no violation), 1 is meta_sac_lag_keep.
    "meta_sac_lag": {"epsilon_nl_weight": {0.0: "meta_sac_lag", 1.0: "meta_sac_lag_nl"},
                     "keep_violations_in_d": {0.0: "meta_sac_lag", 1.0: "meta_sac_lag_keep"}},
    "meta_sac_lag_keep": {"keep_violations_in_d": {0.0: "meta_sac_lag", 1.0: "meta_sac_lag_keep"}},
    # Where RCPO's penalty is (jsrl/agents/rcpo.py): 0 is RCPO-SACv2 (Eq. 2.40), 1 is RCPO's r̂.
    **{name: {"penalty_in_reward": {0.0: "rcpo_sac", 1.0: "rcpo"}} for name in ("rcpo_sac", "rcpo")},
    # ASORL's meta-objective of §4.3.5 (jsrl/agents/asorl.py): each registered variant is ASORL
    # with this leaf's default changed, so a sweep of any of them is labelled by the four names.
    **{name: {"meta_variant": {0.0: "asorl", 1.0: "asorl_d_det", 2.0: "asorl_d0_stoch", 3.0: "asorl_d0_det"}}
       for name in ("asorl", "asorl_d_det", "asorl_d0_stoch", "asorl_d0_det")},
}


def alias(algo: str, sweep_key: str, value) -> str | None:
    """The registered algorithm that ``algo`` with ``sweep_key = value`` is, or None."""
    return SWEEP_ALIASES.get(algo, {}).get(sweep_key, {}).get(float(value))


def method_label(algo: str, point: dict | None) -> str:
    """The method name of a run at sweep ``point`` (key -> value; empty or None: no sweep).

    ``algo`` with each swept value appended as ``key=value``, except that the first key whose
    value :func:`alias` names replaces ``algo`` by that name: ``meta_sac_lag`` at
    epsilon_nl_weight=1 is "meta_sac_lag_nl", and with epsilon_lr=10 swept too
    "meta_sac_lag_nl epsilon_lr=10"."""
    name, rest = algo, []
    for key, value in (point or {}).items():
        named = alias(algo, key, value) if name == algo else None
        if named is not None:
            name = named
        else:
            rest.append(f"{key}={float(value):g}")
    return " ".join([name, *rest])
