"""Host-side logging: per-run CSV/JSONL rows, TensorBoard events, progress line.

Nothing here runs inside ``jit``. One row per (run, chunk): the run index,
its seed and sweep value, env steps, the chunk's training metrics (episode
return, violation rate, losses, α/ν/ε...) and, when an evaluation ran, the
deterministic-policy metrics.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import sys
import time

import numpy as np


def write_atomically(path: str, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file renamed over it: a crash leaves the
    old file or the new one, never a half-written one (a reader such as ``--resume`` trusts it)."""
    tmp = path + ".tmp"
    with open(tmp, "w", newline="") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _scalar(x) -> float:
    x = float(np.asarray(x))
    return x


class MetricsWriter:
    """Appends rows to ``metrics.csv`` and ``metrics.jsonl`` and TensorBoard events.

    Rows are written after every chunk and the files closed again, so a crash
    loses at most the chunk in flight (and :meth:`truncate_after` drops rows
    past the checkpoint a resumed run restarts from).
    """

    def __init__(self, run_dir: str, runs: list[dict], tensorboard: bool = True):
        self.run_dir = run_dir
        self.runs = runs  # per run: {"run": i, "seed": s, <sweep key>: v}
        self.csv_path = os.path.join(run_dir, "metrics.csv")
        self.jsonl_path = os.path.join(run_dir, "metrics.jsonl")
        self._fields: list[str] | None = None
        if os.path.exists(self.csv_path):
            with open(self.csv_path, newline="") as f:
                header = next(csv.reader(f), None)
            self._fields = header
        self._tensorboard = tensorboard
        self._tb: list | None = None  # opened at the first write, after any truncate_after
        self._purge_step: int | None = None

    def _open_tensorboard(self) -> list:
        if not self._tensorboard:
            return []
        from tensorboardX import SummaryWriter

        # purge_step: TensorBoard hides the earlier event files' points at steps >= it, which
        # are the chunks a resumed run lost and now writes again (else each shows twice).
        return [SummaryWriter(os.path.join(self.run_dir, "tb", f"run_{r['run']:03d}"), purge_step=self._purge_step)
                for r in self.runs]

    def truncate_after(self, env_steps: int) -> None:
        """Drop rows written after ``env_steps`` (they belong to chunks a crash lost), and
        have TensorBoard hide the events logged after it. A last line without its newline was
        cut off by the crash mid-write: it is dropped too, whatever it parses to (its chunk was
        never checkpointed, as the rows are written before the checkpoint)."""
        self._purge_step = int(env_steps) + 1
        for path in (self.csv_path, self.jsonl_path):
            if not os.path.exists(path):
                continue
            with open(path, newline="") as f:
                lines = f.readlines()
            if lines and not lines[-1].endswith("\n"):
                lines = lines[:-1]
            if path.endswith(".csv"):
                header, body = lines[:1], lines[1:]
                reader = csv.DictReader(lines)
                kept = [line for line, row in zip(body, reader) if int(row["env_steps"]) <= env_steps]
                lines = header + kept
            else:
                lines = [ln for ln in lines if ln.strip() and json.loads(ln)["env_steps"] <= env_steps]
            write_atomically(path, "".join(lines))

    def _widen_csv(self, fields: list[str]) -> None:
        """(Re)write the CSV header with ``fields``; earlier rows get blanks in new columns."""
        old_rows = []
        if os.path.exists(self.csv_path):
            with open(self.csv_path, newline="") as f:
                old_rows = list(csv.DictReader(f))
        tmp = self.csv_path + ".tmp"
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields, restval="")
            writer.writeheader()
            writer.writerows(old_rows)
        os.replace(tmp, self.csv_path)
        self._fields = fields

    def write(self, env_steps: int, metrics: dict, extra: dict) -> list[dict]:
        """``metrics``: name -> array over runs. Returns the rows written."""
        rows = []
        for i, run in enumerate(self.runs):
            row = {**run, "env_steps": int(env_steps)}
            row.update({k: _scalar(v) for k, v in extra.items()})
            # The run's identity (run, seed, sweep value) wins a name clash: a swept
            # hyperparameter that is also a logged state scalar (epsilon, delta) is
            # logged as "<name>_value" next to the sweep column.
            row.update({(k if k not in run else f"{k}_value"): _scalar(v[i]) for k, v in sorted(metrics.items())})
            rows.append(row)
        new_fields = [k for k in rows[0] if k not in (self._fields or [])]
        if new_fields:
            self._widen_csv((self._fields or []) + new_fields)
        # Each file gets the chunk's rows in one write: a crash cuts at most the last line short
        # (truncate_after drops it).
        text = io.StringIO()
        writer = csv.DictWriter(text, fieldnames=self._fields, extrasaction="ignore", restval="")
        for row in rows:
            writer.writerow({k: ("" if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()})
        with open(self.csv_path, "a", newline="") as f:
            f.write(text.getvalue())
        with open(self.jsonl_path, "a") as f:
            f.write("".join(json.dumps({k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                                        for k, v in row.items()}) + "\n" for row in rows))
        if self._tb is None:
            self._tb = self._open_tensorboard()
        for tb, row in zip(self._tb, rows):
            for k, v in row.items():
                if k not in self.runs[0] and k != "env_steps" and isinstance(v, float) and math.isfinite(v):
                    tb.add_scalar(k, v, env_steps)
            tb.flush()
        return rows

    def close(self) -> None:
        for tb in self._tb or []:
            tb.close()


def _fmt_time(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "--:--:--"
    s = int(seconds)
    return f"{s // 3600:02d}:{s % 3600 // 60:02d}:{s % 60:02d}"


def _fmt_hours(seconds: float) -> str:
    h, m = int(seconds // 3600), int(seconds % 3600 // 60)
    return f"{h} h {m:02d} min" if h else f"{m} min"


def _mean(values) -> float:
    arr = np.asarray(values, dtype=float)
    arr = arr[np.isfinite(arr)]
    return float(arr.mean()) if arr.size else float("nan")


HINT_AFTER_S = 3600.0  # an ETA past this prints the hint line once
HINT = ("hint: at this speed the run takes {eta} on this device; fewer seeds (--seeds), --backend mjx_fast, "
        "smaller nets (--set hidden=64,64) or a GPU make it shorter")


def fmt_metric(x, spec: str) -> str:
    """``x`` formatted by ``spec``; "—" for a metric not logged (NaN, absent)."""
    try:
        x = float(x)
    except (TypeError, ValueError):
        return "—"
    return format(x, spec) if math.isfinite(x) else "—"


class Progress:
    """One live status line (carriage-return updated on a terminal, one line per chunk or block otherwise).

    The ETA counts the random warm-up and the update phase at their own measured speeds (steps/s
    of blocks or chunks that ran only warm-up iterations, and of those that ran updates); until an
    update ran, it says so. ``warmup_steps``: env steps of random actions per run."""

    def __init__(self, label: str, total_steps: int, start_steps: int = 0, stream=None, warmup_steps: int = 0):
        self.label = label
        self.total = total_steps
        self.start_steps = start_steps
        self.warmup_steps = warmup_steps
        self.t0 = time.time()
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.rate = {"warmup": None, "update": None}  # env steps per second per run, latest measured
        self._hinted = False
        self._noted = set()

    def _emit(self, line: str) -> None:
        if self.tty:
            self.stream.write("\r" + line[:200].ljust(200))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def note(self, what: str, once: bool = False) -> None:
        """A status line while something long runs ("compiling…", "random warm-up…")."""
        if once and what in self._noted:
            return
        self._noted.add(what)
        self._emit(f"[{self.label}] {what}")

    def timed(self, steps: int, seconds: float, updated: bool) -> None:
        """``steps`` env steps per run ran in ``seconds``; ``updated``: they ran agent updates."""
        if steps > 0 and seconds > 0:
            self._phase = "update" if updated else "warmup"
            self.rate[self._phase] = steps / seconds

    def eta(self, env_steps: int) -> float | None:
        """Seconds left; None while the update phase has not been timed (and some of it is left)."""
        warm_left = max(min(self.warmup_steps, self.total) - env_steps, 0)
        upd_left = self.total - max(env_steps, min(self.warmup_steps, self.total))
        t = 0.0
        for left, phase in ((warm_left, "warmup"), (upd_left, "update")):
            if left > 0:
                rate = self.rate[phase] or (self.rate["update"] if phase == "warmup" else None)
                if not rate:
                    return None
                t += left / rate
        return t

    def _head(self, env_steps: int) -> list[str]:
        rate = self.rate[getattr(self, "_phase", "update" if env_steps >= self.warmup_steps else "warmup")]
        eta = self.eta(env_steps)
        parts = [f"[{self.label}] {env_steps:,}/{self.total:,} steps ({100 * env_steps / self.total:.0f}%)"]
        if env_steps < self.warmup_steps:
            parts.append("random warm-up…")
        parts.append(f"{fmt_metric(rate, ',.0f')} steps/s/run")
        parts.append(f"ETA {_fmt_time(eta)}" if eta is not None else "ETA after the first updates")
        if eta is not None and eta > HINT_AFTER_S and not self._hinted:
            self._hinted = True
            self._emit(HINT.format(eta=_fmt_hours(eta)))
            if self.tty:
                self.stream.write("\n")
        return parts

    def block(self, env_steps: int) -> str:
        """The line after a block inside a chunk (the chunk's metrics come at its end)."""
        line = " | ".join(self._head(env_steps))
        self._emit(line)
        return line

    def update(self, env_steps: int, metrics: dict, eval_metrics: dict | None = None, timed: bool = True) -> str:
        """The line after a chunk. ``timed``: time the chunk from the previous line (False when its
        blocks were timed through :meth:`timed`)."""
        now = time.time()
        last_t, last_steps = getattr(self, "_last", (self.t0, self.start_steps))
        self._last = (now, env_steps)
        if timed and now > last_t:
            updates = np.asarray(metrics.get("updates", 0), float)
            self.timed(env_steps - last_steps, now - last_t, bool(np.any(updates > 0)))
        parts = self._head(env_steps) + [
            f"return {fmt_metric(_mean(metrics['episode_return']), '.1f')}",
            f"viol {fmt_metric(_mean(metrics['violation_rate']), '.3f')}",
        ]
        if eval_metrics:
            parts.append(f"eval {fmt_metric(_mean(eval_metrics['eval_return']), '.1f')}/"
                         f"{fmt_metric(_mean(eval_metrics['eval_violation_rate']), '.2f')}")
        for k in ("alpha", "nu", "epsilon", "lam", "delta"):
            if k in metrics:
                parts.append(f"{k} {fmt_metric(_mean(metrics[k]), '.3g')}")
        line = " | ".join(parts)
        self._emit(line)
        return line

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
