"""The package as a user gets it: a wheel, installed non-editable into a fresh venv, run from
another folder (URDFs and data found inside the installed package, nothing from the repo)."""

import json
import os
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_wheel_installs_and_runs_a_cycle_from_elsewhere(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                    "-q", "-w", str(wheels), str(ROOT)], check=True, capture_output=True)
    (wheel,) = wheels.glob("solecell-*.whl")
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    py = env_dir / "bin" / "python"
    # the dependencies come from this interpreter's site-packages (a plain path entry: its .pth
    # files, such as an editable install's finder, are not processed); SoleCell from the wheel
    site = Path(subprocess.check_output([str(py), "-c", "import sysconfig; "
                                         "print(sysconfig.get_paths()['purelib'])"], text=True).strip())
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    # --ignore-installed: the editable install seen through deps.pth is neither used nor touched
    subprocess.run([str(py), "-m", "pip", "install", "--no-deps", "--ignore-installed", "-q",
                    str(wheel)], check=True, capture_output=True, env=env)
    work = tmp_path / "elsewhere"
    work.mkdir()
    where = subprocess.check_output([str(py), "-c", "import cell, cell.resources as r; "
                                     "print(cell.__file__); print(r.urdf_path('indy7.urdf'))"],
                                    cwd=work, env=env, text=True).split()
    assert all(str(site) in w for w in where), where  # the installed copy, not the repo's
    proc = subprocess.run([str(env_dir / "bin" / "solecell"), "run", "--out", "run", "--n", "43",
                           "--no-progress"], cwd=work, env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((work / "run" / "summary.json").read_text())["headline"]
    assert summary["coverage"] > 0.95 and summary["knots"] == 43
