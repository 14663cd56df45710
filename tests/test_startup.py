"""Start-up: ``import cell`` and the CLI's parser load nothing heavy; public names resolve lazily;
PyBullet's banner never reaches stderr; numba is loaded only by the stages that use it."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import cell

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("pybullet", "open3d", "numba", "matplotlib", "scipy", "yourdfpy", "trimesh")


def _python(code: str) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter with this checkout first on the path."""
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120)


def _loaded_after(code: str) -> list[str]:
    """The heavy packages in sys.modules after ``code`` ran in a fresh interpreter."""
    proc = _python(f"{code}\nimport json, sys\n"
                   f"print(json.dumps(sorted(m for m in {HEAVY!r} if m in sys.modules)))")
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.splitlines()[-1])


def test_import_cell_and_the_cli_parser_load_nothing_heavy():
    assert _loaded_after("import cell; import cell.errors; cell.cli.build_parser()") == []
    # and the parser really has every subcommand (the lazy imports did not drop one)
    proc = _python("import cell.cli; cell.cli.main(['--help'])")
    assert proc.returncode == 0 and proc.stderr == ""
    listed = re.findall(r"^    (\w+) ", proc.stdout, re.M)
    assert listed == ["sole", "scan", "knots", "plan", "paper", "robot", "run", "line", "replay",
                      "study", "dataset"]


def test_the_planner_stage_loads_numpy_only():
    code = ("import numpy as np, cell\n"
            "k = np.array([(0, 0, 0), (100, 0, 0), (100, 200, 0), (400, 200, 0)], float)\n"
            "for law in cell.TIMING_LAWS:\n"
            "    cell.plan(k, v_max=1000, a_max=2000, timing=law).sample_rate(1000)")
    assert _loaded_after(code) == []


def test_every_public_name_resolves_to_its_module():
    for name in cell.__all__:
        value = getattr(cell, name)
        if name != "__version__":
            module = sys.modules[f"cell.{cell._LAZY[name]}"]
            assert getattr(module, name) is value, name
    assert set(cell.__all__) <= set(dir(cell))
    assert cell.cli.build_parser  # submodules resolve as attributes too
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        cell.no_such_name  # noqa: B018


def test_pybullet_banner_stays_off_stderr():
    # every module that calls PyBullet takes it from cell.world, which imports it quietly
    mods = sorted(p.stem for p in (ROOT / "cell").glob("*.py") if p.stem != "__init__")
    proc = _python("import importlib\n" + "".join(f"importlib.import_module('cell.{m}')\n"
                                                   for m in mods))
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert "pybullet" in _loaded_after("import cell.world")


def test_numba_waits_for_the_first_dispenser():
    """The dispenser's and the IK's compiled loops load numba when first used: importing their
    stages loads none; the first Dispenser does (checked in a fresh interpreter, as a command
    would)."""
    assert "numba" not in _loaded_after("import cell.dispenser, cell.scanner, cell.planner, "
                                        "cell.ik, cell.startpose, cell.jointlimits")
    code = ("import numpy as np\nfrom cell.world import World\nfrom cell.conveyor import URDF_PATH\n"
            "from cell.dispenser import Dispenser, GlueConfig\nwith World() as w:\n"
            "    body = w.load_urdf(URDF_PATH)\n"
            "    Dispenser(w, GlueConfig(), target_bodies=[body], rng=np.random.default_rng(0))")
    assert "numba" in _loaded_after(code)


def test_help_lists_every_command_without_building_their_options():
    # `solecell --help` names each command with its help line, from the modules' HELP, and
    # builds no command's options (their settings modules are not imported)
    code = ("import sys, cell.cli as c; p = c.build_parser(''); "
            "print(sorted(m for m in sys.modules if m in ('cell.cellrun', 'cell.line', 'cell.studies')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}).stdout
    assert out.strip() == "[]"
    from cell.cli import build_parser

    full, lazy = build_parser().format_help(), build_parser("").format_help()
    assert full == lazy  # the same listing either way
    run = build_parser("run")
    assert "--max-tilt" in run._subparsers._group_actions[0].choices["run"].format_help()
