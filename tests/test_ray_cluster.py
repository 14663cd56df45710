"""A real two-node Ray cluster on this machine (issue 14, item 5): ``solecell dataset --backend ray
--ray-address HOST:PORT`` makes samples on both nodes, survives one node killed mid-run with nothing
lost or duplicated, and writes files byte-identical to a local run of the same seed.

The test starts the cluster itself: ``ray start --head`` on 127.0.0.2 and a worker node on
127.0.0.3 (Ray rewrites 127.0.0.1 to the machine's network address, the rest of 127/8 it keeps),
each in its own session, with a private temp folder and a marker in their environment. It stops the
worker node mid-run as a machine going down would: SIGKILL to each of that node's processes, found
by the node's own marker (its `ray start`, raylet, object store, Ray workers); afterwards it kills
every process carrying the test's marker (Ray's workers run in sessions of their own) and checks
none is left.
"""

from __future__ import annotations

import datetime
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path
from types import SimpleNamespace

import pytest
from dataset_samples import array_sample

from cell.dataset import generate_dataset, read_index, verify

pytestmark = pytest.mark.slow

TESTS = Path(__file__).parent
ROOT = TESTS.parent
PYTHONPATH = os.pathsep.join(filter(None, [str(TESTS), str(ROOT), os.environ.get("PYTHONPATH")]))
HEAD_IP, WORKER_IP = "127.0.0.2", "127.0.0.3"
N = 30  # samples: the worker node's first comes after its workers' start-up (imports), mid-run


def free_port(host: str) -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def marked(marker: str) -> list[int]:
    """Process ids of this user's processes whose environment holds ``marker``."""
    pids = []
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            try:
                if marker.encode() in (proc / "environ").read_bytes():
                    pids.append(int(proc.name))
            except OSError:  # gone, or not ours
                pass
    return pids


def wait_until(condition, timeout_s: float, what: str, proc: subprocess.Popen | None = None) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"{what}: the process ended first (status {proc.returncode})")
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {timeout_s:.0f} s")
        time.sleep(0.1)


def start_node(args: list[str], log: Path, env: dict) -> subprocess.Popen:
    """``ray start --block ARGS`` in a session of its own; returns once the node runs."""
    with log.open("w") as f:
        proc = subprocess.Popen([sys.executable, "-m", "ray.scripts.scripts", "start", "--block",
                                 "--disable-usage-stats", "--object-store-memory=80000000",
                                 "--dashboard-agent-listen-port=0", *args],
                                env=env, stdout=f, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        wait_until(lambda: "Ray runtime started" in log.read_text(), 90, f"ray start {' '.join(args)}", proc)
    except AssertionError as exc:
        exc.add_note(log.read_text()[-3000:])
        raise
    return proc


@pytest.fixture
def cluster(tmp_path):
    pytest.importorskip("ray")
    marker = f"solecell-ray-test-{uuid.uuid4().hex}"
    env = {**os.environ, "PYTHONPATH": PYTHONPATH, "RAY_USAGE_STATS_ENABLED": "0",
           "SOLECELL_RAY_TEST": marker}
    temp = Path(tempfile.mkdtemp(prefix="rt-", dir="/tmp"))  # short: Ray's socket paths are limited
    nodes = []
    try:
        port = free_port(HEAD_IP)
        nodes.append(start_node([
            "--head", f"--port={port}", f"--node-ip-address={HEAD_IP}", "--num-cpus=1",
            '--resources={"head_node": 1}', "--include-dashboard=false", f"--temp-dir={temp}"],
            tmp_path / "head.log", env))
        nodes.append(start_node([
            f"--address={HEAD_IP}:{port}", f"--node-ip-address={WORKER_IP}", "--num-cpus=2",
            '--resources={"worker_node": 2}'], tmp_path / "worker.log",
            {**env, "SOLECELL_RAY_NODE": f"worker-{marker}"}))
        yield SimpleNamespace(address=f"{HEAD_IP}:{port}", head=nodes[0], worker=nodes[1], env=env,
                              worker_marker=f"worker-{marker}")
    finally:
        for node in nodes:
            if node.poll() is None:
                os.killpg(node.pid, signal.SIGKILL)
            node.wait(10)
        for pid in marked(marker):  # Ray's workers, in sessions of their own
            os.kill(pid, signal.SIGKILL)
        wait_until(lambda: not marked(marker), 20, "every process of the test's Ray cluster ends")
        shutil.rmtree(temp, ignore_errors=True)


def log_rows(out: Path) -> list[dict]:
    path = out / "log.jsonl"
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except ValueError:  # the line being written
            pass
    return rows


def test_a_dataset_on_two_nodes_survives_losing_one(cluster, tmp_path):
    out, params = tmp_path / "ds", {"n_points": 16, "delay_s": 0.4}
    driver = subprocess.Popen(
        [sys.executable, "-m", "cell.cli", "dataset", "--n", str(N), "--out", str(out), "--seed", "3",
         "--backend", "ray", "--ray-address", cluster.address, "--no-progress",
         "--sample-fn", "dataset_samples.array_sample",
         *(f"--param={k}={v}" for k, v in params.items())],
        cwd=ROOT, env=cluster.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # Samples are made on both nodes: kill the worker node once it has made one.
        wait_until(lambda: any(r["status"] == "done" and r["node_ip"] == WORKER_IP for r in log_rows(out)),
                   90, "a sample made on the worker node", driver)
        # The node's machine goes down: its raylet, object store and workers, running samples too.
        node = marked(cluster.worker_marker)
        assert cluster.worker.pid in node and len(node) >= 3
        for pid in node:
            os.kill(pid, signal.SIGKILL)
        killed = datetime.datetime.now(datetime.timezone.utc)
        before = len(log_rows(out))
        stdout, stderr = driver.communicate(timeout=120)
    finally:
        if driver.poll() is None:
            driver.kill()
            driver.wait()
    assert before < N - 4, "the worker node was killed near the end of the run, not in the middle"
    assert cluster.worker.wait(30) == -signal.SIGKILL
    assert driver.returncode == 0, stderr
    assert stderr == ""  # nothing but the command's own lines, even as a node dies
    assert stdout.splitlines()[0].startswith(f"{out}: {N}/{N} samples complete ({N} made now")
    assert len(stdout.splitlines()) == 2

    rows = read_index(out)
    assert [r["status"] for r in rows] == ["done"] * N
    assert {r["node_ip"] for r in rows} == {HEAD_IP, WORKER_IP} and len({r["node_id"] for r in rows}) == 2
    counts = {ip: sum(r["node_ip"] == ip for r in rows) for ip in (HEAD_IP, WORKER_IP)}
    print(f"samples per node (head {HEAD_IP}, worker {WORKER_IP}): {counts}")  # shown with -s
    # Every sample after the kill, the lost ones Ray ran again included, was made on the head.
    assert all(datetime.datetime.fromisoformat(r["finished_utc"]) < killed
               for r in rows if r["node_ip"] == WORKER_IP)
    # Nothing lost or duplicated: each index stored once, no attempt failed.
    assert sorted(r["index"] for r in log_rows(out)) == list(range(N))
    assert {r["status"] for r in log_rows(out)} == {"done"}
    assert sorted(p.name for p in (out / "samples").iterdir()) == [f"{i:06d}.npz" for i in range(N)]

    local = generate_dataset(N, tmp_path / "local", seed=3, workers=1, sample_fn=array_sample,
                             sample_kwargs=params, progress=False)
    assert local.done == N
    assert [r["sha256"] for r in rows] == [r["sha256"] for r in read_index(tmp_path / "local")]
    for i in range(N):
        name = f"samples/{i:06d}.npz"
        assert (out / name).read_bytes() == (tmp_path / "local" / name).read_bytes()
    assert verify(out).ok
