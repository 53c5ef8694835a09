"""The table of benchmarks/omnisafe_compare.sh from its log: ``python omnisafe_table.py OUT``.

OmniSafe's speed is the mean of its updating epochs after the first (which pays its start-up);
jsrl's is ``throughput.py``'s, taken after its compile. Writes OUT/table.md and prints it.
"""

import json
import sys


def omnisafe_speed(record: dict) -> float:
    """Env steps/s of one OmniSafe run: its updating epochs after the first."""
    epochs = record["steps_per_s_per_epoch"]
    steady = epochs[1:] or epochs
    return sum(steady) / len(steady)


def main(out: str) -> int:
    rows = [json.loads(line) for line in open(f"{out}/log.jsonl")]
    lines = ["| round | OmniSafe SACLag (env steps/s) | jsrl mjx, 1 seed | jsrl positional, 1 seed | "
             "jsrl mjx, 8 seeds (in all) | jsrl MuJoCo C, 1 seed | jsrl MuJoCo C, 8 seeds (in all) |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for k in sorted({r["round"] for r in rows}):
        rr = [r for r in rows if r["round"] == k]
        om = omnisafe_speed(next(r for r in rr if r["impl"] == "omnisafe_saclag"))

        def total(seeds, backend):
            r = next(r for r in rr if r["impl"] == "jsrl" and r["seeds"] == seeds and r["backend"] == backend)
            return r["steps_per_s_per_seed"] * seeds

        def cell(seeds, backend):
            try:
                v = total(seeds, backend)
            except StopIteration:  # a log from before this column existed
                return "—"
            return f"{v:.1f} ({v / om:.2f}×)"

        lines.append(f"| {k} | {om:.1f} | {cell(1, 'mjx')} | {cell(1, 'positional')} | {cell(8, 'mjx')} | "
                     f"{cell(1, 'mujoco')} | {cell(8, 'mujoco')} |")
    text = "\n".join(lines) + "\n"
    open(f"{out}/table.md", "w").write(text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
