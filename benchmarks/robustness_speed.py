"""Benchmark: `robustness` sweep speed, 1 worker against 2 (issue 10 section 4).

The same seeded samples (default 1000 of 10 s, +/-10 % on the paper's config) in this process and
on a 2-process pool; checks that both give identical results and reports the wall times and
their ratio. Goal: at most 60 s on 2 cores, at least 1.7x faster with 2 workers. Prints JSON.

    python benchmarks/robustness_speed.py [--samples 1000] [--duration 10]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from rip_daemon.config import load_config  # noqa: E402
from rip_daemon.robustness.sampling import SweepSpec  # noqa: E402
from rip_daemon.robustness.sweep import run_samples  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=10.0)
    args = ap.parse_args()
    spec = SweepSpec(config=load_config(REPO / "config" / "paper-sim.yaml"), spread=0.1,
                     duration=args.duration, seed=0)
    walls, results = {}, {}
    for workers in (2, 1):
        started = time.perf_counter()
        results[workers] = run_samples(spec, args.samples, workers=workers)
        walls[workers] = time.perf_counter() - started
    identical = json.dumps(results[1], sort_keys=True) == json.dumps(results[2], sort_keys=True)
    print(json.dumps({
        "benchmark": "robustness_speed", "samples": args.samples, "duration_s": args.duration,
        "cores": os.cpu_count(), "wall_s_1_worker": round(walls[1], 2), "wall_s_2_workers": round(walls[2], 2),
        "speedup_2_over_1": round(walls[1] / walls[2], 3), "identical_results": identical,
        "balanced_fraction": sum(s["balanced"] for s in results[2]) / args.samples,
        "meets_goal": walls[2] <= 60.0 and walls[1] / walls[2] >= 1.7 and identical,
    }, indent=2))


if __name__ == "__main__":
    main()
