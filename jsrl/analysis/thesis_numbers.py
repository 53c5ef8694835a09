"""The thesis's own numbers, to print beside jsrl's (``python -m jsrl.table --beside-thesis``).

Only Table 3.3 gives numbers; Figs. 3.4, 4.2 and 4.3 are figures, whose claims are quoted in
docs/results.md instead. Keys are jsrl's task and algorithm names.
"""

from __future__ import annotations

import math

TABLE_3_3_TASKS = {"humanoid_velocity": "Humanoid-Velocity", "franka_close_drawer": "Franka DrawerClose",
                   "car_circle": "Car-Circle2", "fetch_push_topple": "Fetch-Topple", "egg_manipulate": "Egg Manipulate"}
TABLE_3_3_METHODS = ("sac_lag", "rcpo_sac", "rcpo_meta_sac", "meta_sac_lag", "meta_sac_lag_nl")

# Table 3.3 (J_r, J_c) per task, in TABLE_3_3_METHODS' order.
_TABLE_3_3 = {
    "humanoid_velocity": ((956.11, 0.42), (690.66, 0.57), (435.93, 0.91), (812.90, 0.49), (712.72, 0.67)),
    "franka_close_drawer": ((2.19, 0.69), (-67.20, 0.89), (-29.85, 0.85), (63.13, 0.20), (54.02, 0.30)),
    "car_circle": ((11.65, 0.10), (12.67, 0.32), (12.36, 0.24), (13.79, 0.31), (13.95, 0.29)),
    "fetch_push_topple": ((-6.6, 0.66), (6.55, 0.06), (7.6, 0.007), (7.49, 0.004), (4.98, 0.17)),
    "egg_manipulate": ((128.66, 0.21), (121.53, 0.23), (124.99, 0.17), (115.44, 0.11), (109.95, 0.14)),
}


def table_3_3(task: str, method: str) -> tuple[float, float] | None:
    """Table 3.3's (J_r, J_c) for jsrl's ``task`` and ``method``; None where it reports none."""
    if task not in _TABLE_3_3 or method not in TABLE_3_3_METHODS:
        return None
    return _TABLE_3_3[task][TABLE_3_3_METHODS.index(method)]


def _cell(agg: dict, digits: int) -> str:
    mean = agg.get("mean") if agg else None
    if mean is None or not math.isfinite(mean):
        return "—"
    return f"{mean:.{digits}f} ± {agg['std']:.{digits}f}"


def beside_thesis(table: dict) -> str:
    """A markdown section setting each row of ``table`` (jsrl.analysis.tables.build_table) that
    Table 3.3 reports beside the thesis's J_r and J_c; empty when no row is in Table 3.3."""
    lines = []
    for row in table["rows"]:
        thesis = table_3_3(row["task"], row["method"])
        if thesis is None:
            continue
        steps = f"{int(row['env_steps']):,}" + (f" of {int(row['total_steps']):,}" if row.get("total_steps") else "")
        lines.append(f"| {TABLE_3_3_TASKS[row['task']]} | {row['method']} | {_cell(row['J_r'], 2)} | {thesis[0]:g} "
                     f"| {_cell(row['J_c'], 3)} | {thesis[1]:g} | {steps} |")
    if not lines:
        return ""
    head = ["", "Beside the thesis (Table 3.3; the thesis's training length is not stated per task):", "",
            "| Task | Method | jsrl J_r | thesis J_r | jsrl J_c | thesis J_c | jsrl env steps |",
            "|---|---|---|---|---|---|---|"]
    return "\n".join(head + lines) + "\n"
