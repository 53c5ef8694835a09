"""Hand-written jsrl run directories (config.json + metrics.csv) for the analysis tests; no JAX."""

import csv
import json
import math
import os


def write_run_dir(path, algo, env, runs, sweep=None, hparams=None, total_steps=None, legacy_sweep=False, loop=None,
                  defaults=None):
    """``runs``: list of (identity dict, list of per-chunk metric dicts); NaN/None -> blank cell.

    ``sweep``: (key, values) or a tuple of them (a grid). Chunk c ends at env step 100·(c + 1);
    ``total_steps`` goes to config.json's loop section (``loop``: the whole section); ``defaults``
    is config.json's hparam_defaults (omitted, as in directories older than it, when None). ``legacy_sweep`` writes a one-key sweep
    as the {"key", "values"} object of run directories from before grid sweeps.
    """
    os.makedirs(path, exist_ok=True)
    seeds = len({ident["seed"] for ident, _ in runs})
    pairs = () if not sweep else ((sweep,) if isinstance(sweep[0], str) else tuple(sweep))
    cfg = {"algo": algo, "env": env, "seeds": seeds, "hparams": hparams or {},
           "sweep": [{"key": k, "values": list(v)} for k, v in pairs] or None}
    if defaults is not None:
        cfg["hparam_defaults"] = defaults
    if legacy_sweep:
        (key, values), = pairs
        cfg["sweep"] = {"key": key, "values": list(values)}
    if total_steps is not None or loop is not None:
        cfg["loop"] = {**(loop or {}), **({} if total_steps is None else {"total_steps": total_steps})}
    with open(os.path.join(path, "config.json"), "w") as f:
        json.dump(cfg, f)
    rows = []
    for ident, chunks in runs:
        for c, m in enumerate(chunks):
            rows.append({**ident, "env_steps": 100 * (c + 1), **m})
    rows.sort(key=lambda r: (r["env_steps"], r["run"]))  # the runner's order: chunk-major
    fields = list(dict.fromkeys(k for r in rows for k in r))
    with open(os.path.join(path, "metrics.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields, restval="")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if v is None or (isinstance(v, float) and math.isnan(v)) else v) for k, v in r.items()})
    with open(os.path.join(path, "summary.json"), "w") as f:
        json.dump({"algo": algo, "env": env, "sweep_keys": [k for k, _ in pairs], "runs": [], "aggregate": {}}, f)
    return str(path)


def chunks(episodes, violations, returns, evals, extra=None):
    """Per-chunk metric dicts; ``evals``: {chunk index: (eval_return, eval_violation_rate)}."""
    out, cum_v, cum_e = [], 0, 0
    for c, (e, v, r) in enumerate(zip(episodes, violations, returns)):
        cum_v, cum_e = cum_v + v, cum_e + e
        m = {"episodes": e, "violations": v, "episode_return": r, "violation_rate": v / e if e else None,
             "cum_violations": cum_v, "cum_episodes": cum_e, "alpha": 1.0 / (c + 1),
             "eval_return": None, "eval_violation_rate": None}
        if c in evals:
            m["eval_return"], m["eval_violation_rate"] = evals[c]
        m.update({k: v[c] for k, v in (extra or {}).items()})
        out.append(m)
    return out
