"""``solecell dataset``: many cell cycles into one resumable dataset folder (local or Ray);
``solecell dataset verify DIR``: check every sample against the index."""

from __future__ import annotations

import argparse
import json

from ._common import nonnegative_int, positive_int, show_progress


def _param(text: str) -> tuple[str, object]:
    """argparse type: KEY=VALUE, the value read as JSON when it parses (else kept as text)."""
    key, sep, value = text.partition("=")
    if not sep or not key.isidentifier():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE with KEY a Python name, got {text!r}")
    try:
        return key, json.loads(value)
    except ValueError:
        return key, value


HELP = "generate a dataset of cell cycles (resumable; local or Ray), or verify one"
"""The line ``solecell --help`` shows for ``dataset``."""


def add_parser(sub) -> None:
    p = sub.add_parser(
        "dataset", help=HELP,
        description="Generate N samples into DIR: one compressed .npz per sample (or a run folder "
                    "with --sample-format run) and an index.parquet row per sample. Running the "
                    "same command again checks what is there, remakes corrupt samples, completes an "
                    "interrupted set and retries failed samples; other settings are refused. The "
                    "same --seed gives byte-identical sample files whatever the backend, node or "
                    "worker count. 'solecell dataset verify DIR' checks a set against its index.",
        epilog="Read a set in Python with cell.dataset.open(DIR): a lazy sequence of samples.")
    p.add_argument("--n", type=positive_int, help="number of samples (required to generate)")
    p.add_argument("--out", metavar="DIR", help="dataset folder (new, or one to complete; required)")
    p.add_argument("--backend", choices=["local", "ray"], default="local",
                   help="local worker processes (default) or Ray (pip install .[ray])")
    p.add_argument("--workers", type=positive_int,
                   help="worker processes (default: CPU count; with --ray-address: the cluster's CPUs)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="dataset seed (default 0)")
    p.add_argument("--ray-address", metavar="ADDR",
                   help="a running Ray cluster: HOST:PORT of its head, ray://HOST:PORT or auto "
                        "(default: start a local instance)")
    p.add_argument("--sample-fn", metavar="MODULE.FUNCTION", default=None,
                   help="sample function (default cell.datasample.cell_sample)")
    p.add_argument("--sample-format", choices=["npz", "run"], default=None,
                   help="npz: one compressed file of arrays per sample; run: the figure-rich run "
                        "folder (default: the sample function's own)")
    p.add_argument("--param", type=_param, action="append", default=[], metavar="KEY=VALUE",
                   help="keyword argument for the sample function (value as JSON); repeatable")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run, parser=p)
    actions = p.add_subparsers(dest="action", metavar="{verify}")
    v = actions.add_parser("verify", help="check every sample against the index",
                           description="Check every sample of DIR against its index.parquet: the "
                                       "file is there with the listed size and sha256, loads, and is "
                                       "the sample its row says; nothing is missing, failed, pending "
                                       "or extra. Exit status 2 naming each problem.")
    v.add_argument("dir", metavar="DIR", help="dataset folder")
    v.set_defaults(func=run_verify)


def run(args) -> int:
    missing = [f"--{k}" for k in ("n", "out") if getattr(args, k) is None]
    if missing:
        args.parser.error(f"the following arguments are required: {', '.join(missing)}")
    from ..dataset import generate_dataset

    # SIGTERM unwinds as cell.cli.Terminated (exit 143): the index is written on the way out
    res = generate_dataset(args.n, args.out, seed=args.seed, backend=args.backend,
                           workers=args.workers, ray_address=args.ray_address,
                           sample_fn=args.sample_fn, sample_kwargs=dict(args.param),
                           sample_format=args.sample_format, progress=show_progress(args))
    remade = f", {res.remade} corrupt remade" if res.remade else ""
    print(f"{res.out_dir}: {res.done + res.skipped}/{res.n} samples complete "
          f"({res.done} made now, {res.skipped} found complete, {res.failed} failed{remade}) "
          f"in {res.wall_s:.1f} s, {res.samples_per_min:.1f} samples/min "
          f"[{res.backend}, {res.workers} worker{'s' * (res.workers != 1)}, {res.sample_format}]")
    print(f"index: {res.index}")
    if res.failures:
        print("failed samples (run the same command again to retry them):")
        for index, error in res.failures[:20]:
            print(f"  {index}: {error}")
        if len(res.failures) > 20:
            print(f"  ... and {len(res.failures) - 20} more (status 'failed' in the index)")
    return 0 if res.complete else 1


def run_verify(args) -> int:
    from ..dataset import verify
    from ..errors import CellError

    report = verify(args.dir)
    if report.rebuilt:
        print(f"{report.out_dir}: index.parquet was missing; rebuilt from the samples")
    if report.ok:
        print(f"{report.out_dir}: all {report.n} samples match the index (size, sha256, loadable arrays)")
        return 0
    for line in report.problems:
        print(f"  {line}")
    raise CellError(f"{report.out_dir}: {len(report.problems)} problem(s), listed above; "
                    f"{report.checked}/{report.n} samples check out")
