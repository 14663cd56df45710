"""The 3-D replay: scene checks, FK, the self-contained page, run folders, and a real browser.

The browser test drives Debian's headless ``chromium`` over the DevTools protocol on a pipe
(``--remote-debugging-pipe``: JSON messages ending in NUL on file descriptors 3 and 4), with the
standard library only. Its screenshots and figures go to ``tests/artifacts/``.
"""

from __future__ import annotations

import base64
import dataclasses
import json
import os
import re
import select
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pybullet_data
import pytest
import trimesh
import yourdfpy
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from cell.arm import DEFAULT_URDF, fk
from cell.cellrun import RunSettings, run_cell
from cell.cli import main
from cell.errors import InputError, OutputExistsError, RobotModelError
from cell.io import read_csv
from cell.replay import (
    BEAD_RGB,
    DROPLET_COLUMNS,
    ReplayScene,
    arm_frames,
    chain_joints,
    scene_from_run,
    write_droplets_csv,
    write_replay,
)
from cell.scanner import ScannerConfig
from cell.station import CellLayout, load_station

PB = Path(pybullet_data.getDataPath())
KUKA, XARM = PB / "kuka_iiwa" / "model.urdf", PB / "xarm" / "xarm6_robot.urdf"
ARTIFACTS = Path(__file__).parent / "artifacts"
LAYOUT = CellLayout()
HOME_RAD = (0.3, -1.1, -1.25, 1.9, 1.87, 2.4)  # the built-in Indy7, nozzle down over the station
VENDOR = Path(__file__).parents[1] / "cell" / "_vendor" / "three"


# -- a small scene and the page's parts --------------------------------------------------------
def make_scene(urdf=DEFAULT_URDF, tool="tcp", **changes) -> ReplayScene:
    """A 200 x 80 x 20 mm box 'sole' at the station, an elliptic path on its top with droplets
    landing along it over 2 s, and the arm swinging its first joint."""
    names = chain_joints(urdf, tool)
    box = trimesh.creation.box(extents=(200.0, 80.0, 20.0))
    th = np.linspace(0.0, 2 * np.pi, 50, endpoint=False)
    path = np.column_stack([LAYOUT.station_x_mm + 90 * np.cos(th), 30 * np.sin(th), np.full(50, 20.0)])
    t = np.linspace(0.0, 2.0, 21)
    home = np.array(HOME_RAD) if len(names) == 6 else np.zeros(len(names))
    q = home + np.outer(np.sin(np.pi * t), np.eye(len(names))[0] * 0.3)
    scene = ReplayScene(
        belt_centre_mm=(300.0, 0.0, -5.0), belt_size_mm=(2000.0, 400.0, 10.0),
        sole_vertices_mm=box.vertices + [LAYOUT.station_x_mm, 0.0, 10.0], sole_faces=box.faces,
        path_mm=path, path_speed_mm_s=50 + 50 * np.cos(th) ** 2, urdf=str(urdf), joint_names=names,
        t_s=t, q_rad=q, base_position_mm=LAYOUT.base_position_mm,
        base_orientation_xyzw=LAYOUT.base_orientation_xyzw,
        cloud_mm=np.random.default_rng(0).uniform([700, -50, 0], [900, 50, 20], (500, 3)),
        knots_mm=path[::5],
        box_centres_mm=[[620.0, -450.0, -375.0]], box_sizes_mm=[[250.0, 250.0, 750.0]],
        box_quats_xyzw=[LAYOUT.base_orientation_xyzw],
        droplets_mm=path[::-1], droplet_t_s=np.linspace(2.1, 0.1, 50))  # given out of order
    return dataclasses.replace(scene, **changes) if changes else scene


def page_parts(path: Path) -> tuple[dict, dict]:
    """(import map, scene data) of a written replay."""
    html = path.read_text()
    imports = json.loads(re.search(r'<script type="importmap">(.*?)</script>', html, re.S)[1])
    data = json.loads(re.search(r'<script type="application/json" id="replay-data">(.*?)</script>',
                                html, re.S)[1])
    return imports["imports"], data


def f32(b64: str, cols: int) -> np.ndarray:
    return np.frombuffer(base64.b64decode(b64), "<f4").reshape(-1, cols)


@pytest.fixture
def scene():
    return make_scene()


# -- the scene -----------------------------------------------------------------------------------
@pytest.mark.parametrize("change, message", [
    ({"q_rad": np.zeros((21, 5))}, r"Expected q_rad of shape \(21, 6\), got \(21, 5\)"),
    ({"t_s": np.r_[np.linspace(0, 1, 20), 0.5]}, r"t_s must be strictly ascending; t_s\[20\] = 0.5"),
    ({"sole_faces": np.array([[0, 1, 8]])}, r"sole_faces\[0\] = \[0, 1, 8\] indexes outside the 8"),
    ({"sole_faces": np.array([[0.0, 1.0, 2.0]])}, "must be integer vertex indices"),
    ({"path_mm": [[0, 0, 0], [1, np.nan, 0]], "path_speed_mm_s": [0, 1]}, r"path_mm\[1\] is not finite"),
    ({"path_speed_mm_s": np.ones(3)}, r"Expected path_speed_mm_s of shape \(50,\)"),
    ({"droplet_t_s": np.ones(3)}, r"Expected droplet_t_s of shape \(50,\)"),
    ({"base_orientation_xyzw": (0, 0, 0, 2)}, "must be a unit quaternion"),
    ({"box_sizes_mm": [[250.0, 0.0, 750.0]]}, "box_sizes_mm must be > 0"),
    ({"joint_names": ()}, "joint_names must be one or more strings"),
    ({"droplet_radius_mm": 0.0}, "droplet_radius_mm must be > 0"),
])
def test_scene_rejects_bad_input(change, message):
    with pytest.raises(InputError, match=message):
        make_scene(**change)


def test_duration_runs_to_the_last_landing(scene):
    assert scene.duration_s == pytest.approx(2.1)
    assert make_scene(droplets_mm=np.empty((0, 3)), droplet_t_s=[]).duration_s == 2.0


def test_chain_joints_follow_the_urdf_to_the_tool():
    assert chain_joints(DEFAULT_URDF, "tcp") == tuple(f"joint{k}" for k in range(6))
    assert chain_joints(KUKA, "lbr_iiwa_link_7") == tuple(f"lbr_iiwa_joint_{k}" for k in range(1, 8))
    assert chain_joints(KUKA, "lbr_iiwa_link_3") == ("lbr_iiwa_joint_1", "lbr_iiwa_joint_2",
                                                     "lbr_iiwa_joint_3")
    with pytest.raises(RobotModelError, match="no link named 'wrist'; its links are: link0"):
        chain_joints(DEFAULT_URDF, "wrist")


# -- forward kinematics ------------------------------------------------------------------------
@settings(max_examples=25, deadline=None)
@given(urdf=st.sampled_from([DEFAULT_URDF, KUKA, XARM]), seed=st.integers(0, 2**31))
def test_link_poses_match_yourdfpy(urdf, seed):
    ref = yourdfpy.URDF.load(str(urdf), load_meshes=False)
    names = tuple(ref.actuated_joint_names)
    q = np.random.default_rng(seed).uniform(-np.pi, np.pi, len(names))
    scene = make_scene(urdf, tool=ref.robot.links[-1].name, joint_names=names, t_s=[0.0, 1.0],
                       q_rad=[q, q], droplets_mm=np.empty((0, 3)), droplet_t_s=[])
    _, links, poses = arm_frames(scene, fps=2.0)
    ref.update_cfg(dict(zip(names, q, strict=True)))
    base = np.eye(4)
    base[:3, :3] = Rotation.from_quat(scene.base_orientation_xyzw).as_matrix()
    base[:3, 3] = scene.base_position_mm
    for k, link in enumerate(links):
        want = ref.get_transform(frame_to=link, frame_from=ref.base_link).copy()
        want[:3, 3] *= 1000.0
        for frame in poses:  # q is held: every frame is the same pose
            np.testing.assert_allclose(frame[k], base @ want, atol=1e-9)


def test_tool_pose_matches_pybullet_at_the_station(world, scene):
    arm = load_station(world, LAYOUT)
    times, links, poses = arm_frames(scene, fps=10.0, links=("tcp",))
    q = np.column_stack([np.interp(times, scene.t_s, scene.q_rad[:, k]) for k in range(6)])
    pos, rot = fk(arm, q)
    np.testing.assert_allclose(poses[:, 0, :3, 3], pos, atol=1e-6)
    np.testing.assert_allclose(poses[:, 0, :3, :3], rot, atol=1e-7)  # PyBullet: float32 inside


def test_frames_span_the_timeline_evenly(scene):
    times, links, poses = arm_frames(scene, fps=30.0)
    assert times[0] == 0.0 and times[-1] == pytest.approx(2.1)
    assert np.diff(times).max() <= 1 / 30 + 1e-12 and len(times) == 64
    assert links[0] == "link0" and poses.shape == (64, 12, 4, 4)
    np.testing.assert_allclose(poses[:, 0], np.broadcast_to(poses[0, 0], (64, 4, 4)))  # fixed base
    with pytest.raises(RobotModelError, match="no link.*wrist"):
        arm_frames(scene, links=("wrist",))
    still = make_scene(t_s=[0.0], q_rad=[HOME_RAD], droplets_mm=np.empty((0, 3)), droplet_t_s=[])
    times, _, poses = arm_frames(still)  # one joint sample: two equal frames, 1/30 s apart
    assert times.tolist() == pytest.approx([0.0, 1 / 30]) and np.array_equal(poses[0], poses[1])


# -- the page ------------------------------------------------------------------------------------
def test_page_is_self_contained_and_holds_the_scene(tmp_path, scene):
    out = write_replay(tmp_path / "replay.html", scene)
    html = out.read_text()
    assert not re.search(r"\bsrc\s*=|<link\b", html)  # nothing loaded from elsewhere
    imports, data = page_parts(out)
    assert set(imports) == {"three", "three/addons/controls/OrbitControls.js"}
    for url, name in zip(imports.values(), ("three.module.min.js", "OrbitControls.js"), strict=True):
        prefix = "data:text/javascript;base64,"
        assert url.startswith(prefix) and base64.b64decode(url[len(prefix):]) == (VENDOR / name).read_bytes()
    np.testing.assert_allclose(f32(data["knots"], 3), scene.knots_mm, atol=1e-4)
    drops, land = f32(data["droplets"]["p"], 3), f32(data["droplets"]["t"], 1)[:, 0]
    assert np.all(np.diff(land) >= 0) and land[0] == pytest.approx(0.1)  # sorted by landing
    np.testing.assert_allclose(drops, scene.path_mm, atol=1e-4)
    assert data["droplets"]["rgb"] == list(BEAD_RGB)
    links = [link["name"] for link in data["arm"]["links"]]
    assert links[:2] == ["link0", "link1"] and "tcp" not in links  # tcp has no visual
    poses = f32(data["arm"]["poses"], 7).reshape(data["frames"], len(links), 7)
    np.testing.assert_allclose(np.linalg.norm(poses[..., 3:], axis=2), 1.0, atol=1e-6)
    np.testing.assert_allclose(poses[0, 0, :3], LAYOUT.base_position_mm, atol=1e-3)
    assert data["duration_s"] == pytest.approx(2.1) and data["frame_dt_s"] <= 1 / 30
    assert data["path"]["range"] == [scene.path_speed_mm_s.min(), 100.0]


def test_same_scene_same_bytes_and_no_clobber(tmp_path, scene):
    a = write_replay(tmp_path / "a.html", scene)
    b = write_replay(tmp_path / "b.html", make_scene())
    assert a.read_bytes() == b.read_bytes()
    with pytest.raises(OutputExistsError):
        write_replay(a, scene)
    write_replay(a, make_scene(title="again"), force=True)
    assert "<title>again</title>" in a.read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.html", "b.html"]  # no temporary left


def test_cloud_is_thinned_to_every_kth_point(tmp_path, scene):
    _, data = page_parts(write_replay(tmp_path / "r.html", scene, max_cloud_points=120))
    np.testing.assert_allclose(f32(data["cloud"], 3), scene.cloud_mm[::5], atol=1e-4)


@pytest.mark.parametrize("urdf, tool, n_links", [(KUKA, "lbr_iiwa_link_7", 8), (XARM, "link6", 7)])
def test_mesh_arms_are_decimated_and_keep_their_shape(tmp_path, urdf, tool, n_links):
    _, data = page_parts(write_replay(tmp_path / "r.html", make_scene(urdf, tool)))
    links = data["arm"]["links"]
    assert len(links) == n_links  # package:// (xarm) and relative (kuka) mesh paths resolve
    ref = yourdfpy.URDF.load(str(urdf), load_meshes=False)
    for link in links:
        v = np.vstack([f32(p["v"], 3) for p in link["parts"]])
        faces = sum(len(base64.b64decode(p["f"])) // 12 for p in link["parts"])
        assert 0 < faces <= 4000
        (vis,) = ref.link_map[link["name"]].visuals
        original = trimesh.load(urdf.parent / vis.geometry.mesh.filename.removeprefix("package://"),
                                force="mesh")
        original.apply_transform(vis.origin if vis.origin is not None else np.eye(4))
        np.testing.assert_allclose(v.min(0), 1000 * original.bounds[0], atol=3.0)  # mm
        np.testing.assert_allclose(v.max(0), 1000 * original.bounds[1], atol=3.0)


def test_missing_mesh_file_is_a_model_error(tmp_path):
    urdf = tmp_path / "arm.urdf"
    urdf.write_text("""<robot name="one"><link name="base"/>
      <link name="tip"><visual><geometry><mesh filename="package://nope/tip.stl"/></geometry></visual></link>
      <joint name="j1" type="revolute"><parent link="base"/><child link="tip"/><axis xyz="0 0 1"/>
        <limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>""")
    with pytest.raises(RobotModelError, match="mesh file package://nope/tip.stl not found"):
        write_replay(tmp_path / "r.html", make_scene(urdf, "tip"))
    assert not (tmp_path / "r.html").exists()


# -- run folders and the command line ----------------------------------------------------------
def test_droplets_csv_round_trip(tmp_path):
    p = np.arange(12.0).reshape(4, 3)
    cols = read_csv(write_droplets_csv(tmp_path / "droplets.csv", p, [0.5, 0.25, 1.0, 2.0]),
                    DROPLET_COLUMNS)
    np.testing.assert_allclose(np.column_stack([cols[c] for c in DROPLET_COLUMNS]),
                               np.column_stack([p, [0.5, 0.25, 1.0, 2.0]]))


def test_scene_from_run_names_what_is_missing(tmp_path):
    with pytest.raises(InputError, match="no such run folder"):
        scene_from_run(tmp_path / "nope")
    (tmp_path / "settings.json").write_text(json.dumps({"settings": {}}))
    with pytest.raises(InputError, match="no summary.json; is this a finished run folder"):
        scene_from_run(tmp_path)


def test_cli_bad_run_dir_exits_2_with_one_line(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no such run folder" in err


# -- a real run --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A real cell cycle (DIRECT mode, coarse scan, 43 knots): its folder holds replay.html and
    the droplets (``droplets.csv``)."""
    out = tmp_path_factory.mktemp("replay") / "run"
    run_cell(RunSettings(n_knots=43, scanner=ScannerConfig(spacing_mm=0.5, rate_hz=250.0)), out)
    return out


@pytest.mark.slow
def test_the_cell_writes_its_replay(run_dir):
    page = (run_dir / "replay.html").read_text()
    assert page.lower().startswith("<!doctype html>") and not re.search(r"(src|href)=\"https?:", page)
    assert (run_dir / "replay.html").stat().st_size < 15e6
    assert len(read_csv(run_dir / "droplets.csv")["t_s"]) > 1000


@pytest.mark.slow
def test_scene_from_run_puts_everything_at_the_station(run_dir):
    scene = scene_from_run(run_dir)
    lo, hi = scene.sole_vertices_mm.min(0), scene.sole_vertices_mm.max(0)
    assert lo[0] < LAYOUT.station_x_mm < hi[0] and lo[2] == pytest.approx(0.0, abs=1e-6)
    for pts in (scene.knots_mm, scene.path_mm, scene.droplets_mm):  # on the sole, not the belt
        assert np.all((pts[:, :2] > lo[:2]) & (pts[:, :2] < hi[:2])) and np.all(pts[:, 2] > 1.0)
    on_sole = scene.cloud_mm[scene.cloud_mm[:, 2] > 2.0]  # scan points of the sole overlay it
    assert np.percentile(np.linalg.norm(on_sole[:, :2] - (lo + hi)[:2] / 2, axis=1), 99) < 150
    # the arm's FK of joints.csv lands on the commanded TCP of tracking.csv
    times, _, poses = arm_frames(scene, fps=30.0, links=("tcp",))
    track = read_csv(run_dir / "tracking.csv")
    inside = times <= track["t_s"][-1]
    want = np.column_stack([np.interp(times[inside], track["t_s"], track[c])
                            for c in ("cmd_x_mm", "cmd_y_mm", "cmd_z_mm")])
    assert np.abs(poses[inside, 0, :3, 3] - want).max() < 0.05
    assert scene.droplet_t_s.max() <= scene.duration_s and len(scene.droplets_mm) > 1000


@pytest.mark.slow
def test_scene_from_run_reads_joint_names_and_the_old_columns(run_dir, tmp_path):
    new = scene_from_run(run_dir)
    old = tmp_path / "old"
    shutil.copytree(run_dir, old)
    cols = read_csv(old / "joints.csv")
    q = np.column_stack([cols[f"{n}_rad"] for n in new.joint_names])
    np.savetxt(old / "joints.csv", np.column_stack([cols["t_s"], q]), delimiter=",",
               header=",".join(["t_s"] + [f"q{k + 1}_rad" for k in range(q.shape[1])]),
               comments="")
    np.testing.assert_allclose(scene_from_run(old).q_rad, new.q_rad, atol=1e-9)
    np.savetxt(old / "joints.csv", np.column_stack([cols["t_s"], q, q[:, :1]]), delimiter=",",
               header=",".join(["t_s", *[f"{n}_rad" for n in new.joint_names], "extra_rad"]),
               comments="")
    with pytest.raises(InputError, match="extra_rad are not on the chain"):
        scene_from_run(old)


@pytest.mark.slow
def test_cli_writes_the_run_replay(run_dir, tmp_path, capsys):
    assert main(["replay", str(run_dir)]) == 2  # the run's own replay is never overwritten
    assert "exists already" in capsys.readouterr().err
    out = tmp_path / "again.html"
    assert main(["replay", str(run_dir), "-o", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    assert out.stat().st_size <= 15e6
    assert main(["replay", str(run_dir), "-o", str(out), "--force"]) == 0


# -- a real browser ------------------------------------------------------------------------------
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--enable-unsafe-swiftshader")  # software WebGL, opted in: --disable-gpu
VIEWPORT = (1280, 800)


class Chromium:
    """Headless Chromium on a DevTools pipe; ``events`` keeps every event it sent."""

    def __init__(self, exe: str, profile: Path, log):
        import fcntl

        def high(fd):  # above 9, so the redirections below cannot clobber it
            new = fcntl.fcntl(fd, fcntl.F_DUPFD, 10)
            os.close(fd)
            return new

        to_r, self._to = os.pipe()
        self._from, from_w = os.pipe()
        to_r, from_w = high(to_r), high(from_w)
        args = [*CHROMIUM_FLAGS, f"--user-data-dir={profile}", "--remote-debugging-pipe", "about:blank"]
        self.proc = subprocess.Popen(
            ["bash", "-c", f'exec "$0" "$@" 3<&{to_r} 4>&{from_w} {to_r}<&- {from_w}>&-', exe, *args],
            pass_fds=(to_r, from_w), stdout=log, stderr=log)
        os.close(to_r)
        os.close(from_w)
        self._buf, self._id, self.events = b"", 0, []
        page = next(t for t in self.call("Target.getTargets")["targetInfos"] if t["type"] == "page")
        self.session = self.call("Target.attachToTarget", targetId=page["targetId"],
                                 flatten=True)["sessionId"]
        for domain in ("Runtime", "Log", "Page"):
            self.call(f"{domain}.enable", page=True)
        self.call("Emulation.setDeviceMetricsOverride", page=True, width=VIEWPORT[0],
                  height=VIEWPORT[1], deviceScaleFactor=1, mobile=False)

    def call(self, method: str, *, page: bool = False, timeout: float = 120.0, **params):
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params}
        if page:
            msg["sessionId"] = self.session
        os.write(self._to, json.dumps(msg).encode() + b"\0")
        end = time.monotonic() + timeout
        while True:
            while b"\0" not in self._buf:
                left = end - time.monotonic()
                if left <= 0 or not select.select([self._from], [], [], left)[0]:
                    raise TimeoutError(f"{method}: chromium gave no answer in {timeout:g} s")
                chunk = os.read(self._from, 1 << 20)
                if not chunk:
                    raise RuntimeError(f"{method}: chromium closed the pipe")
                self._buf += chunk
            raw, self._buf = self._buf.split(b"\0", 1)
            reply = json.loads(raw)
            if reply.get("id") != self._id:
                self.events.append(reply)
            elif "error" in reply:
                raise RuntimeError(f"{method}: {reply['error']}")
            else:
                return reply["result"]

    def evaluate(self, expression: str):
        r = self.call("Runtime.evaluate", page=True, expression=expression, awaitPromise=True,
                      returnByValue=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expression}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def open(self, url: str, timeout: float = 120.0):
        self.call("Page.navigate", page=True, url=url)
        end = time.monotonic() + timeout
        while not self.evaluate("Boolean(window.replay && window.replay.ready)"):
            assert time.monotonic() < end, f"{url} not ready in {timeout:g} s: {self.errors()}"
            time.sleep(0.1)

    def screenshot(self, path: Path) -> np.ndarray:
        """Save a PNG of the viewport; returns its (H, W, 3) uint8 pixels."""
        from matplotlib.image import imread

        path.write_bytes(base64.b64decode(self.call("Page.captureScreenshot", page=True,
                                                    format="png")["data"]))
        return np.round(imread(path)[..., :3] * 255).astype(np.uint8)

    def errors(self) -> list[str]:
        """Console errors, uncaught exceptions and error log entries of the page so far."""
        out = []
        for e in self.events:
            kind, p = e.get("method"), e.get("params", {})
            if kind == "Runtime.consoleAPICalled" and p["type"] in ("error", "assert"):
                out.append(" ".join(str(a.get("value", a.get("description"))) for a in p["args"]))
            elif kind == "Runtime.exceptionThrown":
                d = p["exceptionDetails"]
                out.append(d.get("exception", {}).get("description") or d["text"])
            elif kind == "Log.entryAdded" and p["entry"]["level"] == "error":
                out.append(p["entry"]["text"])
        return out

    def close(self):
        try:
            self.call("Browser.close", timeout=10.0)
        except (TimeoutError, RuntimeError, OSError):
            pass
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        os.close(self._to)
        os.close(self._from)


def chromium_or_skip() -> str:
    exe = shutil.which("chromium") or ("/usr/bin/chromium" if os.access("/usr/bin/chromium", os.X_OK)
                                       else None)
    if exe is None:
        pytest.skip("Debian's chromium is not installed (./setup.sh dev,ray installs it with "
                    "apt-get as root or with passwordless sudo; or: sudo apt-get install -y chromium)")
    return exe


def bead_fraction(pixels: np.ndarray, points_px: np.ndarray, radius: int = 3) -> float:
    """Fraction of the points with a pixel of the bead's colour within ``radius`` pixels."""
    bead = np.abs(pixels.astype(int) - BEAD_RGB).max(axis=2) <= 40
    hits = [bead[max(0, y - radius):y + radius + 1, max(0, x - radius):x + radius + 1].any()
            for x, y in np.round(points_px).astype(int)]
    return float(np.mean(hits))


@pytest.mark.slow
def test_replay_in_headless_chromium(run_dir, tmp_path):
    exe = chromium_or_skip()
    scene = scene_from_run(run_dir)
    page = write_replay(tmp_path / "replay.html", scene)
    ARTIFACTS.mkdir(exist_ok=True)
    with open(ARTIFACTS / "chromium.log", "wb") as log:
        browser = Chromium(exe, tmp_path / "profile", log)
        figures, start_pixels = drive(browser, page, scene)
    (ARTIFACTS / "replay_browser.json").write_text(json.dumps(figures, indent=2) + "\n")
    print(f"replay in chromium: {figures}; screenshots in {ARTIFACTS}")
    assert figures["console_errors"] == []
    assert figures["bead_fraction_end"] > 0.85  # the arm hides part of the seam from above
    assert figures["bead_fraction_end_bead_only"] > 0.98  # the whole loop is glued
    assert 0.3 < figures["bead_fraction_mid_bead_only"] < 0.7  # droplets land over time...
    assert not (np.abs(start_pixels.astype(int) - BEAD_RGB).max(axis=2) <= 40).any()  # ...none at 0
    assert figures["bead_fraction_start"] == 0.0


# switches the arm and the knots (drawn over the bead) on or off, then redraws
TOGGLE = ("[...document.querySelectorAll('#layers label')].filter((l) => ['arm', 'knots']"
          ".includes(l.textContent.trim())).forEach((l) => l.querySelector('input').click()); "
          "window.replay.setTime(window.replay.time)")


def drive(browser: Chromium, page: Path, scene: ReplayScene) -> tuple[dict, np.ndarray]:
    """Top view at the end (with and without the arm and knots, which hide part of the path from
    above), half-way and at the start (bead fractions along the glue path), the frame rate, and
    the default view at the end; returns (figures, the pixels at the start)."""
    shot = {}
    try:
        browser.open(f"{page.as_uri()}#t=end&view=top")
        rim = scene.path_mm[:: max(1, len(scene.path_mm) // 300)]  # the glue path, ~300 samples
        px = np.array(browser.evaluate(f"window.replay.project({json.dumps(rim.tolist())})"))
        panels = browser.evaluate("[...document.querySelectorAll('.panel')].map((e) => {"
                                  "const r = e.getBoundingClientRect(); "
                                  "return [r.left, r.top, r.right, r.bottom]; })")
        clear = np.all((px >= 4) & (px < np.array(VIEWPORT) - 4), axis=1)
        for x0, y0, x1, y1 in panels:  # samples under the legend or the time bar do not count
            clear &= ~((px[:, 0] > x0 - 4) & (px[:, 0] < x1 + 4) & (px[:, 1] > y0 - 4) & (px[:, 1] < y1 + 4))
        assert clear.mean() > 0.9, "the top view should show the whole glue path"
        shot["end"] = browser.screenshot(ARTIFACTS / "replay_end_top.png")
        browser.evaluate(TOGGLE)
        shot["end_bead_only"] = browser.screenshot(ARTIFACTS / "replay_end_top_bead_only.png")
        browser.evaluate(f"window.replay.setTime({scene.duration_s / 2})")
        shot["mid_bead_only"] = browser.screenshot(ARTIFACTS / "replay_mid_top_bead_only.png")
        browser.evaluate(TOGGLE)
        browser.evaluate("window.replay.setTime(0)")
        shot["start"] = browser.screenshot(ARTIFACTS / "replay_start_top.png")
        fps = browser.evaluate("window.replay.measureFps(2)")
        browser.call("Page.navigate", page=True, url="about:blank")
        browser.open(f"{page.as_uri()}#t=end")  # the default 3-D view, kept for people to look at
        browser.screenshot(ARTIFACTS / "replay_end_3d.png")
        errors = browser.errors()
    finally:
        browser.close()
    figures = {f"bead_fraction_{k}": bead_fraction(v, px[clear]) for k, v in shot.items()}
    figures.update(fps_software_webgl=fps, bytes=page.stat().st_size, console_errors=errors)
    return figures, shot["start"]
