"""experiments/collect_gpu.sh: GPU runs packed on the device become tables and figures here."""

import os
import subprocess

import pytest


ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

def test_collector_puts_a_sorl_delta_sweeps_configured_delta_beside_the_other_methods(tmp_path):
    """experiments/collect_gpu.sh: table.md and fig4_5 hold registered algorithms only, so a SORL Δ
    sweep's Δ = 50 seeds are "sorl" there (pooled with a plain sorl run); table_delta.md keeps
    every Δ."""
    import json
    import tarfile

    from run_dirs import chunks, write_run_dir

    calls = tmp_path / "call"
    sweep = [({"run": 2 * j + i, "seed": i, "delta": d}, chunks([2] * 3, [1] * 3, [1.0] * 3, {2: (10.0 * j + i, 0.0)}))
             for j, d in enumerate((-100.0, 50.0, 300.0)) for i in range(2)]
    write_run_dir(calls / "walker_velocity" / "sorl_delta" / "run", "sorl", "walker_velocity", sweep,
                  sweep=("delta", (-100.0, 50.0, 300.0)), hparams={"delta": 50.0})
    write_run_dir(calls / "walker_velocity" / "asorl" / "run", "asorl", "walker_velocity", [
        ({"run": 0, "seed": 0}, chunks([2] * 3, [0] * 3, [1.0] * 3, {2: (3.0, 0.0)}))])
    earlier = write_run_dir(tmp_path / "earlier" / "sorl", "sorl", "walker_velocity", [
        ({"run": 0, "seed": 9}, chunks([2] * 3, [0] * 3, [1.0] * 3, {2: (40.0, 0.0)}))], hparams={"delta": 50.0})
    files_at = tmp_path / "files_at"
    files_at.mkdir()
    with tarfile.open(files_at / "runs.tar.gz", "w:gz") as tar:
        tar.add(calls / "walker_velocity", arcname="walker_velocity")
    dest = tmp_path / "dest"
    subprocess.run(["bash", "experiments/collect_gpu.sh", str(files_at), str(dest), earlier], cwd=ROOT,
                   check=True, stdout=subprocess.DEVNULL, timeout=300)
    rows = {r["method"]: r for r in json.loads((dest / "table.json").read_text())["rows"]}
    assert set(rows) == {"sorl", "asorl"}
    assert rows["sorl"]["J_r"]["n"] == 3 and rows["sorl"]["J_r"]["mean"] == pytest.approx((10 + 11 + 40) / 3)
    delta_rows = json.loads((dest / "table_delta.json").read_text())["rows"]
    assert sorted(r["method"] for r in delta_rows) == ["sorl delta=-100", "sorl delta=300", "sorl delta=50"]
    for png in ("fig4_5.png", "fig4_2.png"):
        assert (dest / png).read_bytes()[:4] == b"\x89PNG"
