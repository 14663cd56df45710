"""``solecell dataset``: many cell cycles into one resumable dataset folder (local or Ray)."""

from __future__ import annotations

import argparse
import json

from ._common import nonnegative_int, positive_int


def _param(text: str) -> tuple[str, object]:
    """argparse type: KEY=VALUE, the value read as JSON when it parses (else kept as text)."""
    key, sep, value = text.partition("=")
    if not sep or not key.isidentifier():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE with KEY a Python name, got {text!r}")
    try:
        return key, json.loads(value)
    except ValueError:
        return key, value


def add_parser(sub) -> None:
    p = sub.add_parser("dataset", help="generate a dataset of cell cycles (resumable; local or Ray)",
                       description="Generate N samples into DIR: one folder per sample, a "
                                   "manifest.jsonl row per sample. Running the same command again "
                                   "completes an interrupted set and retries failed samples; other "
                                   "settings are refused. The same --seed gives byte-identical "
                                   "sample files whatever the backend or worker count.")
    p.add_argument("--n", type=positive_int, required=True, help="number of samples")
    p.add_argument("--out", required=True, metavar="DIR", help="dataset folder (new, or one to complete)")
    p.add_argument("--backend", choices=["local", "ray"], default="local",
                   help="local worker processes (default) or Ray (pip install .[ray])")
    p.add_argument("--workers", type=positive_int,
                   help="worker processes (default: CPU count; with --ray-address: the cluster's CPUs)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="dataset seed (default 0)")
    p.add_argument("--ray-address", metavar="ADDR",
                   help="address of a running Ray cluster (default: start a local instance)")
    p.add_argument("--sample-fn", metavar="MODULE.FUNCTION", default=None,
                   help="sample function (default cell.cellrun.dataset_sample)")
    p.add_argument("--param", type=_param, action="append", default=[], metavar="KEY=VALUE",
                   help="keyword argument for the sample function (value as JSON); repeatable")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..dataset import generate_dataset

    res = generate_dataset(args.n, args.out, seed=args.seed, backend=args.backend,
                           workers=args.workers, ray_address=args.ray_address,
                           sample_fn=args.sample_fn, sample_kwargs=dict(args.param),
                           progress=not args.no_progress)
    print(f"{res.out_dir}: {res.done + res.skipped}/{res.n} samples complete "
          f"({res.done} made now, {res.skipped} found complete, {res.failed} failed) "
          f"in {res.wall_s:.1f} s, {res.samples_per_min:.1f} samples/min "
          f"[{res.backend}, {res.workers} worker{'s' * (res.workers != 1)}]")
    print(f"manifest: {res.manifest}")
    if res.failures:
        print("failed samples (run the same command again to retry them):")
        for index, error in res.failures[:20]:
            print(f"  {index}: {error}")
        if len(res.failures) > 20:
            print(f"  ... and {len(res.failures) - 20} more (status 'failed' in the manifest)")
    return 0 if res.complete else 1
