"""Benchmark of dataset generation: samples per minute with 1 and 2 local workers, per-stage times.

The sample function is the real one, ``cell.cellrun.dataset_sample`` (a random sole, pose and
scanner noise, a full cell cycle, knots at 169 / 85 / 43). 1 worker runs in this process after one
warm-up sample (imports, JIT); 2 workers are spawned processes, and their time includes starting
them and their warm-up, amortised over ``--n`` samples, as a user of ``solecell dataset`` pays.

"Once started" rates count from each worker's first finished sample (finish times in the
manifest), leaving out process start-up.

Run: ``.venv/bin/python benchmarks/bench_dataset.py [--n 24]``. Timings on a shared machine are
noisy: read the ratios, measured in the same run.
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from cell.dataset import generate_dataset, read_manifest


def sample_function() -> tuple[str, dict]:
    """(dotted path, kwargs) of the sample function to measure: the real cell cycle."""
    return "cell.cellrun.dataset_sample", {}


def steady_rate(rows: list[dict], workers: int) -> float:
    """Samples per minute once every worker has finished its first sample (start-up excluded)."""
    ends = sorted(datetime.datetime.fromisoformat(r["finished_utc"]).timestamp() for r in rows)[workers - 1:]
    return 60.0 * (len(ends) - 1) / (ends[-1] - ends[0])


def stage_table(rows: list[dict]) -> str:
    """Median seconds per stage (and per sample) of the done rows."""
    stages = sorted({k for r in rows for k in (r["timings_s"] or {})})
    cells = [f"{s} {np.median([r['timings_s'][s] for r in rows]) * 1e3:.1f} ms" for s in stages]
    cells.append(f"whole sample {np.median([r['wall_s'] for r in rows]) * 1e3:.1f} ms")
    return ", ".join(cells)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=24, help="samples per measured run")
    parser.add_argument("--seed", type=int, default=0, help="dataset seed")
    args = parser.parse_args(argv)
    fn, kwargs = sample_function()
    print(f"sample function: {fn}" + ("" if fn.startswith("cell.") else
                                     " (cell.cellrun.dataset_sample does not exist yet)"))
    with tempfile.TemporaryDirectory() as tmp:
        generate_dataset(1, Path(tmp) / "warm", seed=args.seed, workers=1, sample_fn=fn,
                         sample_kwargs=kwargs, progress=False)
        rate, steady = {}, {}
        for workers in (1, 2):
            res = generate_dataset(args.n, Path(tmp) / f"w{workers}", seed=args.seed, workers=workers,
                                   sample_fn=fn, sample_kwargs=kwargs, progress=False)
            if not res.complete:
                print(f"{workers} worker(s): {res.failed} sample(s) failed: {res.failures[0]}")
                return 1
            rows = read_manifest(res.manifest)
            rate[workers], steady[workers] = res.samples_per_min, steady_rate(rows, workers)
            print(f"{workers} worker{'s' * (workers > 1)}: {args.n} samples in {res.wall_s:.2f} s = "
                  f"{rate[workers]:.1f} samples/min ({steady[workers]:.1f} once started); "
                  f"per sample: {stage_table(rows)}")
    print(f"scaling 2 workers / 1 worker: {rate[2] / rate[1]:.2f}x overall, "
          f"{steady[2] / steady[1]:.2f}x once started (ideal 2.00x on 2 free cores; "
          f"{os.cpu_count()} CPUs here, shared with other jobs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
