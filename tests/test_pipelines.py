"""The pipelines are thin scripts over the CLI: each runs, and the paper simulation end to end."""

import runpy
import sys
from pathlib import Path

import pytest

PIPELINES = sorted((Path(__file__).resolve().parents[1] / "pipelines").glob("*.py"))


@pytest.mark.parametrize("script", PIPELINES, ids=[p.stem for p in PIPELINES])
def test_pipeline_help(script, monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", [str(script), "--help"])
    with pytest.raises(SystemExit) as exc:
        runpy.run_path(str(script), run_name="__main__")
    assert exc.value.code == 0
    assert "usage:" in capsys.readouterr().out


def test_paper_simulation_pipeline(tmp_path, monkeypatch):
    out = tmp_path / "paper"
    monkeypatch.setattr(sys, "argv", ["paper_simulation.py", "-o", str(out), "--repeats", "1"])
    with pytest.raises(SystemExit) as exc:
        runpy.run_path(str(PIPELINES[0].parent / "paper_simulation.py"), run_name="__main__")
    assert exc.value.code == 0 and (out / "summary.md").is_file()
