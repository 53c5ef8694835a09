"""jsrl.table --beside-thesis: Table 3.3's own numbers beside jsrl's, row by row."""

import math

from jsrl.analysis.thesis_numbers import beside_thesis, table_3_3


def _row(task, method, jr, jc, steps=30_000, total=40_000):
    return {"task": task, "method": method, "env_steps": float(steps), "total_steps": total,
            "J_r": {"mean": jr, "std": 0.5}, "J_c": {"mean": jc, "std": 0.01}}


def test_table_3_3_is_read_by_task_and_method():
    assert table_3_3("car_circle", "meta_sac_lag") == (13.79, 0.31)
    assert table_3_3("fetch_push_topple", "rcpo_meta_sac") == (7.6, 0.007)
    assert table_3_3("humanoid_velocity", "meta_sac_lag_nl") == (712.72, 0.67)
    assert table_3_3("walker_velocity", "sac_lag") is None  # not a Table 3.3 task
    assert table_3_3("car_circle", "meta_sac_lag_practical") is None  # not a thesis method


def test_rows_the_thesis_reports_sit_beside_its_numbers():
    md = beside_thesis({"rows": [_row("car_circle", "sac_lag", 0.29, 0.024),
                                 _row("car_circle", "sac_lag_practical", 0.37, 0.02),
                                 _row("walker_velocity", "sac_lag", 100.0, 1.0)]})
    lines = [line for line in md.splitlines() if line.startswith("| Car") or line.startswith("| walker")]
    assert lines == ["| Car-Circle2 | sac_lag | 0.29 ± 0.50 | 11.65 | 0.024 ± 0.010 | 0.1 | 30,000 of 40,000 |"]


def test_no_row_of_table_3_3_gives_no_section_and_a_missing_mean_is_a_dash():
    assert beside_thesis({"rows": [_row("hopper_velocity", "sorl", 1.0, 0.5)]}) == ""
    md = beside_thesis({"rows": [_row("egg_manipulate", "rcpo_sac", math.nan, 0.2)]})
    assert "| Egg Manipulate | rcpo_sac | — | 121.53 | 0.200 ± 0.010 | 0.23 |" in md
