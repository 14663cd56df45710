"""``solecell plan`` in-process: outputs, options, and every bad input (exit 2, one line)."""

import numpy as np
import pytest

from cell.cli import main

KNOTS = "x_mm,y_mm,z_mm\n0,0,0\n100,0,0\n100,200,0\n400,200,0\n400,0,0\n"


@pytest.fixture
def knots_csv(tmp_path):
    p = tmp_path / "knots.csv"
    p.write_text(KNOTS)
    return p


def test_plan_writes_trajectory_and_figure(knots_csv, tmp_path, capsys):
    out, fig = tmp_path / "traj.csv", tmp_path / "fig.png"
    assert main(["plan", str(knots_csv), "-o", str(out), "--beta", "0", "--v-max", "1000",
                 "--a-max", "3000", "--rate", "500", "--plot", str(fig)]) == 0
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert out.read_text().splitlines()[0].startswith("t_s,x_mm,y_mm,z_mm,vx_mm_s")
    assert data[0, 0] == 0 and data[-1, 0] == pytest.approx(2.3596956, rel=1e-6)
    np.testing.assert_allclose(np.diff(data[:-1, 0]), 0.002, rtol=1e-6)
    assert fig.stat().st_size > 10_000
    assert "duration 2.3597 s" in capsys.readouterr().out


@pytest.mark.parametrize("timing", ["time-optimal", "constant-speed"])
def test_plan_closed_loop_with_other_laws(tmp_path, timing):
    th = np.linspace(0, 2 * np.pi, 30, endpoint=False)
    k = tmp_path / "loop.csv"
    np.savetxt(k, np.column_stack([100 * np.cos(th), 50 * np.sin(th), 0 * th]), delimiter=",",
               header="x_mm,y_mm,z_mm", comments="")
    out = tmp_path / "t.csv"
    assert main(["plan", str(k), "-o", str(out), "--timing", timing, "--speed", "100", "--closed"]) == 0
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[-1, 1:4], data[0, 1:4], atol=1e-9)
    assert np.linalg.norm(data[:, 4:7], axis=1).max() <= 1000 * (1 + 1e-9)


def run_err(argv, capsys):
    """Exit status and stderr of ``solecell argv`` (argparse usage errors exit via SystemExit)."""
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    return code, capsys.readouterr().err.strip()


@pytest.mark.parametrize("extra, message", [
    (["--beta", "2"], "argument --beta: must be in [0, 1], got 2"),
    (["--v-max", "-1"], "argument --v-max: must be a finite number > 0, got -1"),
    (["--a-max", "0"], "argument --a-max: must be a finite number > 0, got 0"),
    (["--rate", "abc"], "argument --rate: not a number: 'abc'"),
    (["--timing", "fast"], "argument --timing: invalid choice: 'fast'"),
    (["--closed"], "uniform-scale' cannot start and stop at rest on a periodic loop"),
])
def test_bad_options_exit_2_with_one_line(knots_csv, tmp_path, capsys, extra, message):
    code, err = run_err(["plan", str(knots_csv), "-o", str(tmp_path / "t.csv"), *extra], capsys)
    assert code == 2
    assert message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "t.csv").exists()


@pytest.mark.parametrize("content, message", [
    ("x_mm,y_mm\n0,0\n1,1\n", "missing column(s) z_mm"),
    ("x_mm,y_mm,z_mm\n", "no data rows"),
    ("x_mm,y_mm,z_mm\n0,0,0\n", "at least 2 distinct knots, got 1"),
    ("x_mm,y_mm,z_mm\n0,0,0\n1,0,0\n1,0,0\n", "knots 1 and 2 coincide"),
    ("x_mm,y_mm,z_mm\n0,0,0\nnan,0,0\n", "knot 1 is not finite"),
    ("x_mm,y_mm,z_mm\n0,0,zero\n", "not a numeric CSV"),
])
def test_bad_knot_files(tmp_path, capsys, content, message):
    k = tmp_path / "k.csv"
    k.write_text(content)
    code, err = run_err(["plan", str(k), "-o", str(tmp_path / "t.csv")], capsys)
    assert code == 2 and message in err and len(err.splitlines()) == 1


def test_missing_file_and_no_overwrite(knots_csv, tmp_path, capsys):
    code, err = run_err(["plan", str(tmp_path / "nope.csv"), "-o", str(tmp_path / "t.csv")], capsys)
    assert code == 2 and "nope.csv: no such file" in err
    out = tmp_path / "t.csv"
    out.write_text("mine")
    code, err = run_err(["plan", str(knots_csv), "-o", str(out)], capsys)
    assert code == 2 and "exists already" in err and out.read_text() == "mine"
    assert main(["plan", str(knots_csv), "-o", str(out), "--force"]) == 0
    assert out.read_text().startswith("t_s,")


def test_duplicates_dropped_on_request(tmp_path, capsys):
    k = tmp_path / "k.csv"
    k.write_text("x_mm,y_mm,z_mm\n0,0,0\n1,0,0\n1,0,0\n2,0,0\n")
    assert main(["plan", str(k), "-o", str(tmp_path / "t.csv"), "--drop-duplicates"]) == 0
    assert "dropped 1 duplicate" in capsys.readouterr().out
