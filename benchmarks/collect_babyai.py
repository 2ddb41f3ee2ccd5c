"""Collection throughput (demonstrations per second) of `parl data collect`, as JSON.

Collects ``--num`` trajectories of a setting into a temporary directory with ``--workers``
processes (the real collection path: planner + oracle controller + low-level recording + gzip'd
HDF5 shards) and reports wall time and demos/s, plus the single-process cost of one demo without
writing. Run under ``nice -n 19`` on a shared machine and say so.

    python benchmarks/collect_babyai.py --setting key-door --num 5000 --workers 2
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--setting", default="key-door")
    ap.add_argument("--num", type=int, default=5000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--shard-size", type=int, default=500)
    ap.add_argument("--failure-prob", type=float, default=0.2)
    args = ap.parse_args()

    from parl.data.collect import CollectConfig, collect
    from parl.data.demos import collect_trajectory
    from parl.envs.babyai import make

    env = make(args.setting)
    start = time.perf_counter()
    single = 200
    for seed in range(single):
        collect_trajectory(env, 10**6 + seed, args.failure_prob)
    per_demo = (time.perf_counter() - start) / single

    config = CollectConfig(
        args.setting, args.num, seed=0, failure_prob=args.failure_prob, shard_size=args.shard_size
    )
    with tempfile.TemporaryDirectory(dir=os.environ.get("TMPDIR")) as tmp:
        start = time.perf_counter()
        collect(Path(tmp) / "bench", config, workers=args.workers, progress=False)
        seconds = time.perf_counter() - start
        size = sum(p.stat().st_size for p in (Path(tmp) / "bench").iterdir())
    print(
        json.dumps(
            {
                "benchmark": "collect_babyai",
                "setting": args.setting,
                "trajectories": args.num,
                "workers": args.workers,
                "cpus": os.cpu_count(),
                "seconds": round(seconds, 2),
                "demos_per_s": round(args.num / seconds, 1),
                "single_process_ms_per_demo_no_write": round(per_demo * 1000, 2),
                "bytes_per_demo": round(size / args.num),
                "load_average_1m": round(os.getloadavg()[0], 2),
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
