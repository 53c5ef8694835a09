"""Runs spread over devices: same per-seed results on 1 or 4 devices (to float32
round-off), padding never
reported, and a checkpoint written on 4 devices resumes on 2.

CPU devices are forced with XLA_FLAGS, which must be set before JAX starts, so
the scenario runs in a child process (tests/sharding_scenario.py).
"""

import json
import os
import subprocess
import sys


def test_sharded_runs_match_single_device_and_resume_across_device_counts(tmp_path):
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=4", "JAX_PLATFORMS": "cpu"}
    script = os.path.join(os.path.dirname(__file__), "sharding_scenario.py")
    p = subprocess.run([sys.executable, script, str(tmp_path)], env=env, capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    report = json.loads(p.stdout.strip().splitlines()[-1])
    assert report["devices"] == 4
    assert report["state_shards"] == 4  # the run axis really is split over the 4 devices
    assert report["logged_runs"] == [0, 1, 2]  # 3 seeds padded to 4: padding never logged
    assert report["summary_runs"] == 3
    # Same per-seed results up to float32 round-off: a device holding 1 run instead of
    # 3 runs differently shaped (vmapped) kernels, so bits can differ in the last place.
    assert report["one_vs_four_max_abs_diff"] < 1e-4, report
    assert report["resumed_on_2_max_abs_diff"] < 1e-4, report
