"""Median rollout, update and total seconds per iteration of every cell in a result store.

python benchmarks/iteration_times.py RESULTS_DIR
"""

from __future__ import annotations

import json
import statistics
import sys
from pathlib import Path


def main(root: Path) -> None:
    print(f"{'cell':<56} {'iters':>5} {'rollout s':>9} {'update s':>9} {'total s':>8} {'env steps/s':>11}")
    for log in sorted(root.rglob("iterations.jsonl")):
        rows = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
        if not rows:
            continue
        rollout = statistics.median(r["rollout_s"] for r in rows)
        update = statistics.median(r["update_s"] for r in rows)
        rate = statistics.median(r["env_steps_per_s"] for r in rows)
        cell = str(log.parent.relative_to(root))
        print(f"{cell:<56} {len(rows):>5} {rollout:>9.1f} {update:>9.1f} {rollout + update:>8.1f} {rate:>11.0f}")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
