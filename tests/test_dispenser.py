"""The glue dispenser: droplets land where the nozzle was, misses, flow, modes, budget, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cell.dispenser import (
    SPEED_SIGNALS,
    Deposit,
    Dispenser,
    GlueConfig,
    check_particle_budget,
    expected_droplets,
)
from cell.errors import InputError, LimitError, SimulationError
from cell.quality import measure_deposit
from cell.world import World

SLAB = (200.0, 120.0, 20.0)  # a box "sole": x in [-100, 100], y in [-60, 60], z in [0, 20]
TOP = SLAB[2]
DOWN = np.array([0.0, 0.0, -1.0])
POINT = GlueConfig(cone_half_angle_deg=0.0, orifice_diameter_mm=0.0)  # no scatter


# -- problem factories ----------------------------------------------------------------------------
def add_box(world, size, centre, rgba=(0.8, 0.7, 0.6, 1.0)):
    """A static box mesh of ``size`` (mm) whose centre is ``centre`` (world, mm): its body id."""
    box = trimesh.creation.box(size)
    return world.add_mesh(box.vertices, box.faces, position_mm=centre, rgba=rgba)


def slab_cell(world, *, belt=True):
    """The slab on a belt: (slab id, belt id or None)."""
    slab = add_box(world, SLAB, (0.0, 0.0, TOP / 2))
    belt_id = add_box(world, (2000.0, 800.0, 5.0), (0.0, 0.0, -2.5)) if belt else None
    return slab, belt_id


def run_line(disp, start, end, speed, *, z=TOP + 10.0, direction=DOWN, dt=1e-3):
    """Move the nozzle from ``start`` to ``end`` (x, y) at ``speed`` and height ``z``, dispensing
    at every step; returns the final time."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    length = np.linalg.norm(end - start)
    u = (end - start) / length
    n = int(round(length / speed / dt))
    v = np.array([*(speed * u), 0.0])
    for k in range(1, n + 1):
        t = k * dt
        xy = start + u * speed * t
        disp.step(t, (xy[0], xy[1], z), direction, v)
    return n * dt


def ballistic_landing(p0, v0, g, z_top):
    """Where a droplet from p0 with velocity v0 under gravity g (mm, s) meets the plane z_top."""
    a, b, c = 0.5 * g[2], v0[2], p0[2] - z_top
    t = (-b - math.sqrt(b * b - 4 * a * c)) / (2 * a)
    return p0 + v0 * t + 0.5 * g * t * t


# -- landing where the nozzle was -----------------------------------------------------------------
def test_glue_lands_on_the_slab_under_the_moving_nozzle(world, rng):
    slab, _ = slab_cell(world)
    disp = Dispenser(world, POINT, target_bodies=[slab], rng=rng)
    speed, y = 100.0, 10.0
    run_line(disp, (-60.0, y), (60.0, y), speed)
    dep = disp.finish()
    assert dep.emitted_count == 1800  # 150 mm^3/s * 1.2 s / 0.1 mm^3
    assert dep.missed_count == 0 and dep.landed_count == 1800
    assert set(dep.hit_body.tolist()) == {slab}
    # each droplet left the nozzle at (x(t_emit), y, 30) with (v, 0, -exit): the exact landing
    x0 = -60.0 + speed * dep.emit_times_s
    p0 = np.column_stack([x0, np.full_like(x0, y), np.full_like(x0, TOP + 10.0)])
    v0 = np.array([speed, 0.0, -POINT.exit_speed_mm_s])
    expect = np.array([ballistic_landing(p, v0, world.gravity_mm_s2, TOP) for p in p0])
    # swept rays are chords of the parabola: off by at most |g| dt^2 / 8 = 1.2e-3 mm
    np.testing.assert_allclose(dep.points_mm, expect, atol=2e-3)
    np.testing.assert_allclose(dep.points_body_mm, dep.points_mm - [0.0, 0.0, TOP / 2], atol=1e-9)
    # 10 mm down at 1 m/s, a little faster under gravity: 9.55 ms
    g, v = -world.gravity_mm_s2[2], POINT.exit_speed_mm_s
    t_fall = (math.sqrt(v * v + 2 * g * 10.0) - v) / g
    np.testing.assert_allclose(dep.land_times_s - dep.emit_times_s, t_fall, atol=2e-6)


def test_rays_every_other_step_land_the_same_glue_within_the_chord_error(world):
    slab, _ = slab_cell(world)
    deps, calls = [], []
    for k in (1, 2):
        cfg = GlueConfig(ray_interval_steps=k)
        disp = Dispenser(world, cfg, target_bodies=[slab], rng=np.random.default_rng(4))
        run_line(disp, (-50.0, 5.0), (50.0, 5.0), 100.0)  # 1000 steps
        calls.append(disp.timing.steps)  # ray tests cast
        deps.append(disp.finish())
    assert calls == [1000, 500]
    one, two = deps
    assert one.emitted_count == two.emitted_count == 1500 and two.missed_count == 0
    np.testing.assert_array_equal(one.emit_times_s, two.emit_times_s)
    # chord error |g| (2 dt)^2 / 8 = 4.9e-3 mm instead of 1.2e-3 mm
    np.testing.assert_allclose(two.points_mm, one.points_mm, atol=2 * 9810.0 * 4e-6 / 8)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tilt=st.floats(0.0, 35.0), azimuth=st.floats(0.0, 360.0), height=st.floats(3.0, 40.0),
       x=st.floats(-50.0, 50.0), y=st.floats(-15.0, 15.0), exit_speed=st.floats(200.0, 3000.0))
def test_a_tilted_static_nozzle_hits_the_ballistic_landing_point(tilt, azimuth, height, x, y,
                                                                  exit_speed):
    with World() as world:
        slab, _ = slab_cell(world)
        cfg = GlueConfig(cone_half_angle_deg=0.0, orifice_diameter_mm=0.0,
                         exit_speed_mm_s=exit_speed, flow_mm3_s=1000.0)
        disp = Dispenser(world, cfg, target_bodies=[slab], rng=np.random.default_rng(0))
        a, b = math.radians(tilt), math.radians(azimuth)
        d = np.array([math.sin(a) * math.cos(b), math.sin(a) * math.sin(b), -math.cos(a)])
        p = np.array([x, y, TOP + height])
        for k in range(1, 6):
            disp.step(k * 1e-3, p, d, (0.0, 0.0, 0.0))
        dep = disp.finish()
        assert dep.emitted_count == 50 and dep.missed_count == 0
        expect = ballistic_landing(p, exit_speed * d, world.gravity_mm_s2, TOP)
        # the chord's sagitta over one step, |g| dt^2 / 8, seen at the slant of the flight
        tol = 9810.0 * 1e-6 / 8 / math.cos(math.radians(40.0))
        np.testing.assert_allclose(dep.points_mm, np.tile(expect, (50, 1)), atol=tol)


def test_scatter_spreads_droplets_by_cone_and_orifice(world, rng):
    slab, _ = slab_cell(world)
    cfg = GlueConfig(cone_half_angle_deg=5.0, orifice_diameter_mm=1.0, flow_mm3_s=2000.0)
    disp = Dispenser(world, cfg, target_bodies=[slab], rng=rng)
    for k in range(1, 501):
        disp.step(k * 1e-3, (0.0, 0.0, TOP + 10.0), DOWN, (0.0, 0.0, 0.0))
    dep = disp.finish()
    r = np.hypot(dep.points_mm[:, 0], dep.points_mm[:, 1])
    # the cone reaches 10 mm * tan(5 deg) = 0.87 mm (a bit more as gravity bends nothing
    # sideways), plus the orifice radius 0.5 mm
    assert dep.landed_count == 10000
    assert 1.2 < r.max() <= 10.0 * math.tan(math.radians(5.0)) + 0.5 + 1e-6
    assert abs(dep.points_mm[:, 0].mean()) < 0.02 and abs(dep.points_mm[:, 1].mean()) < 0.02


# -- misses ---------------------------------------------------------------------------------------
def test_droplets_on_belt_and_robot_are_missed(world, rng):
    slab, belt = slab_cell(world)
    robot = add_box(world, (20.0, 40.0, 3.0), (30.0, 0.0, TOP + 4.0))  # between nozzle and slab
    disp = Dispenser(world, POINT, target_bodies=[slab], rng=rng)
    run_line(disp, (-150.0, 0.0), (150.0, 0.0), 100.0)
    dep = disp.finish()
    assert dep.emitted_count == 4500
    # 100 of 300 mm over the belt, 20 mm over the "robot", 180 mm over the slab
    assert dep.missed_on(belt) / 4500 == pytest.approx(100 / 300, abs=0.01)
    assert dep.missed_on(robot) / 4500 == pytest.approx(20 / 300, abs=0.01)
    assert dep.landed_count / 4500 == pytest.approx(180 / 300, abs=0.01)
    assert dep.missed_on(-1) == 0
    assert dep.missed_fraction == pytest.approx(dep.missed_count / 4500)
    on_belt = dep.missed_points_mm[dep.missed_body == belt]
    np.testing.assert_allclose(on_belt[:, 2], 0.0, atol=1e-9)
    assert np.all(np.abs(on_belt[:, 0]) > 99.0)
    on_robot = dep.missed_points_mm[dep.missed_body == robot]
    on_top = np.abs(on_robot[:, 2] - (TOP + 5.5)) < 1e-9
    on_side = np.abs(on_robot[:, 0] - 20.0) < 1e-9  # droplets move with the nozzle: -x face
    assert np.all(on_top | on_side) and on_side.sum() == 4


def test_droplets_that_fall_past_everything_or_fly_too_long_are_missed(world, rng):
    slab, _ = slab_cell(world, belt=False)
    disp = Dispenser(world, GlueConfig(floor_z_mm=-50.0), target_bodies=[slab], rng=rng)
    for k in range(1, 101):  # beside the slab, nothing below
        disp.step(k * 1e-3, (150.0, 0.0, 30.0), DOWN, (0.0, 0.0, 0.0))
    dep = disp.finish()
    assert dep.emitted_count == 150 and dep.missed_on(-1) == 150 and dep.landed_count == 0
    assert np.all(dep.missed_points_mm[:, 2] < -50.0)
    up = Dispenser(world, GlueConfig(max_flight_s=0.05), target_bodies=[slab], rng=rng)
    for k in range(1, 101):
        up.step(k * 1e-3, (0.0, 0.0, 30.0), (0.0, 0.0, 1.0), (0.0, 0.0, 0.0))
    dep = up.finish()  # terminates: every droplet times out
    assert dep.missed_on(-1) == 150 and dep.missed_fraction == 1.0
    assert np.all(dep.missed_points_mm[:, 2] > 30.0)  # still on the way up


def test_a_moving_sole_gets_its_bead_in_its_own_frame(world, rng):
    slab, _ = slab_cell(world)
    disp = Dispenser(world, POINT, target_bodies=[slab], rng=rng)
    belt_speed = 50.0
    for k in range(1, 1001):  # the nozzle stands still, the slab moves +x at 50 mm/s
        t = k * 1e-3
        world.set_pose(slab, (belt_speed * t, 0.0, TOP / 2))
        disp.step(t, (0.0, 0.0, TOP + 10.0), DOWN, (0.0, 0.0, 0.0))
    dep = disp.finish()
    assert dep.landed_count == 1500
    np.testing.assert_allclose(dep.points_mm[:, 0], 0.0, atol=1e-6)  # world: one spot
    # in the slab's frame: a line along -x at the belt speed, the slab's top at +10 mm
    # (the pose is read at the step that sees the landing; the slab stops at t = 1 s)
    expect_x = -belt_speed * np.minimum(dep.land_times_s, 1.0)
    np.testing.assert_allclose(dep.points_body_mm[:, 0], expect_x, atol=belt_speed * 1e-3 + 1e-6)
    np.testing.assert_allclose(dep.points_body_mm[:, 2], TOP / 2, atol=1e-9)


# -- flow -----------------------------------------------------------------------------------------
def test_emitted_volume_is_exact_over_irregular_steps(world, rng):
    slab, _ = slab_cell(world)
    cfg = GlueConfig(flow_mm3_s=137.0, droplet_volume_mm3=0.07)
    disp = Dispenser(world, cfg, target_bodies=[slab], rng=rng)
    t0 = t = 0.01
    lag = []
    for _ in range(2000):
        disp.step(t, (0.0, 0.0, 30.0), DOWN, (0.0, 0.0, 0.0))
        # the first call covers one world step before its t
        flowed = cfg.flow_mm3_s * (t - t0 + world.timestep_s)
        lag.append(flowed - disp.emitted_count * cfg.droplet_volume_mm3)
        t += 1e-3 * (0.5 + rng.random())
    lag = np.array(lag)
    assert lag.min() >= -1e-9 and lag.max() < cfg.droplet_volume_mm3  # never a droplet behind
    assert disp.finish().emitted_count == disp.emitted_count


def test_droplets_leave_at_exact_volume_intervals(world, rng):
    slab, _ = slab_cell(world)
    cfg = GlueConfig(flow_mm3_s=137.0, droplet_volume_mm3=0.07)
    disp = Dispenser(world, cfg, target_bodies=[slab], rng=rng)
    for k in range(1, 1001):
        disp.step(k * 1e-3, (0.0, 0.0, 30.0), DOWN, (0.0, 0.0, 0.0))
    dep = disp.finish()
    assert dep.emitted_count == math.floor(137.0 * 1.0 / 0.07)  # 1957
    te = np.sort(dep.emit_times_s)
    np.testing.assert_allclose(np.diff(te), 0.07 / 137.0, rtol=1e-9)
    np.testing.assert_allclose(te[0], 0.07 / 137.0, rtol=1e-9)  # flow starts at t = 0


def test_speed_synchronised_volume_follows_path_length_and_is_capped(world, rng):
    slab, _ = slab_cell(world)
    cfg = GlueConfig(flow_mode="speed-synchronised", nominal_speed_mm_s=100.0)
    disp = Dispenser(world, cfg, target_bodies=[slab], rng=rng)
    run_line(disp, (-60.0, 0.0), (0.0, 0.0), 40.0)  # 60 mm in 1.5 s at 40 mm/s
    assert disp.emitted_count * 0.1 == pytest.approx(150.0 / 100.0 * 60.0, abs=0.1)
    assert disp.flow_mm3_s(40.0) == pytest.approx(60.0)
    assert disp.flow_mm3_s(1000.0) == pytest.approx(150.0 * 3.0)  # the pump's cap
    assert disp.flow_mm3_s(0.0) == 0.0
    still = Dispenser(world, cfg, target_bodies=[slab], rng=rng)
    still.step(1e-3, (0.0, 0.0, 30.0), DOWN, (0.0, 0.0, 0.0))
    with pytest.raises(SimulationError, match="emitted no droplet"):
        still.finish()


def test_the_execution_hook_dispenses_along_the_tcp_z_axis(world, rng):
    slab, _ = slab_cell(world)
    disp = Dispenser(world, POINT, target_bodies=[slab], rng=rng)
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])  # z down
    for i in range(100):
        disp.on_step(i, (i + 1) * 1e-3, (5.0, -3.0, TOP + 10.0), tilt, (0.0, 0.0, 0.0))
    dep = disp.finish()
    assert dep.landed_count == 150
    np.testing.assert_allclose(dep.points_mm, np.tile([5.0, -3.0, TOP], (150, 1)), atol=1e-9)


def test_valve_off_emits_nothing_but_droplets_keep_flying(world, rng):
    slab, _ = slab_cell(world)
    disp = Dispenser(world, POINT, target_bodies=[slab], rng=rng)
    for k in range(1, 6):
        disp.step(k * 1e-3, (0.0, 0.0, 30.0), DOWN, (0.0, 0.0, 0.0))
    assert disp.emitted_count == 7  # 5 ms * 150 mm^3/s = 0.75 mm^3
    n = disp.emitted_count
    for k in range(6, 40):
        disp.step(k * 1e-3, (0.0, 0.0, 30.0), DOWN, (0.0, 0.0, 0.0), on=False)
    assert disp.emitted_count == n and disp.flying_count == 0


def circle_run(world, slab, mode, rng, radius=40.0):
    """The nozzle around a circle over the slab, slowing from 100 to 30 mm/s four times: the
    deposit measured along the circle."""
    cfg = GlueConfig(flow_mode=mode, flow_mm3_s=150.0, nominal_speed_mm_s=100.0)
    disp = Dispenser(world, cfg, target_bodies=[slab], rng=rng)
    phi = np.linspace(0.0, 2 * np.pi, 20001)
    speed = 65.0 + 35.0 * np.cos(4 * phi)  # mm/s along the circle
    t_of_phi = np.concatenate([[0.0], np.cumsum(radius * np.diff(phi) / speed[1:])])
    dt = 1e-3
    for k in range(1, int(t_of_phi[-1] / dt) + 1):
        t = k * dt
        f = np.interp(t, t_of_phi, phi)
        v = np.interp(f, phi, speed)
        c, s = math.cos(f), math.sin(f)
        disp.step(t, (radius * c, radius * s, TOP + 10.0), DOWN, (-v * s, v * c, 0.0))
    dep = disp.finish()
    th = np.linspace(0.0, 2 * np.pi, 2000, endpoint=False)
    path = np.column_stack([radius * np.cos(th), radius * np.sin(th), np.full_like(th, TOP)])
    return dep, measure_deposit(dep, path - [0.0, 0.0, TOP / 2])  # slab frame


def test_speed_synchronised_flow_keeps_the_bead_even_where_the_robot_slows(world):
    slab, _ = slab_cell(world)
    _, const = circle_run(world, slab, "constant", np.random.default_rng(1))
    _, sync = circle_run(world, slab, "speed-synchronised", np.random.default_rng(1))
    cv_const = const.width_stats["std"] / const.width_stats["mean"]
    cv_sync = sync.width_stats["std"] / sync.width_stats["mean"]
    assert const.coverage == 1.0 and sync.coverage == 1.0
    # constant flow: 1.5..5 mm^3/mm, width ~ sqrt -> about 3.5 .. 6 mm
    assert const.width_stats["max"] / const.width_stats["min"] > 1.5
    assert cv_const > 0.15 and cv_sync < 0.05 and cv_sync < cv_const / 4
    assert abs(sync.offset_stats["mean"]) < 0.05  # the bead is centred on the path


# -- reproducibility and budget -------------------------------------------------------------------
def deposit_arrays(dep: Deposit):
    return [dep.points_mm, dep.emit_times_s, dep.land_times_s, dep.missed_points_mm]


def test_same_seed_same_deposit_other_seed_other_deposit(world):
    slab, _ = slab_cell(world)
    runs = []
    for seed in (7, 7, 8):
        disp = Dispenser(world, GlueConfig(), target_bodies=[slab],
                         rng=np.random.default_rng(seed))
        run_line(disp, (-20.0, 0.0), (20.0, 0.0), 100.0)
        runs.append(deposit_arrays(disp.finish()))
    for a, b in zip(runs[0], runs[1], strict=True):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(runs[0][0], runs[2][0])


def test_particle_budget_is_refused_before_anything_runs(world, rng):
    cfg = GlueConfig(flow_mm3_s=150.0, droplet_volume_mm3=0.1, max_particles=10_000)
    assert expected_droplets(cfg, 7.0) == 10_500
    with pytest.raises(SimulationError, match=r"would create 10500 droplets, more than "
                                              r"max_particles=10000"):
        check_particle_budget(cfg, 7.0)
    assert check_particle_budget(cfg, 6.0) == 9000
    sync = GlueConfig(flow_mode="speed-synchronised", max_particles=10_000)
    assert check_particle_budget(sync, 7.0, path_length_mm=600.0) == 9000
    with pytest.raises(SimulationError, match="would create 10500 droplets"):
        check_particle_budget(sync, 7.0, path_length_mm=700.0)
    assert expected_droplets(sync, 1.0) == 4500  # no length: bounded by the capped flow
    slab, _ = slab_cell(world)
    with pytest.raises(SimulationError, match="max_particles=10000"):
        Dispenser(world, cfg, target_bodies=[slab], rng=rng, duration_s=7.0)
    small = Dispenser(world, GlueConfig(max_particles=10), target_bodies=[slab], rng=rng)
    with pytest.raises(SimulationError, match="would exceed max_particles=10"):
        for k in range(1, 100):
            small.step(k * 1e-3, (0.0, 0.0, 30.0), DOWN, (0.0, 0.0, 0.0))


# -- bad input ------------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, match", [
    ({"flow_mm3_s": 0.0}, "flow_mm3_s must be a finite number > 0, got 0.0"),
    ({"droplet_volume_mm3": -1.0}, "droplet_volume_mm3"),
    ({"exit_speed_mm_s": float("nan")}, "exit_speed_mm_s"),
    ({"cone_half_angle_deg": 90.0}, "cone_half_angle_deg must be < 90"),
    ({"orifice_diameter_mm": -0.1}, "orifice_diameter_mm"),
    ({"max_particles": 0}, "max_particles must be an int > 0"),
    ({"ray_interval_steps": 1.5}, "ray_interval_steps must be an int > 0, got 1.5"),
    ({"max_flow_factor": 0.5}, "max_flow_factor must be >= 1"),
])
def test_bad_glue_settings_are_refused(kwargs, match):
    with pytest.raises(LimitError, match=match):
        GlueConfig(**kwargs)


def test_bad_flow_mode_and_bad_steps_are_refused(world, rng):
    with pytest.raises(InputError, match=r"flow_mode must be one of .*'pulsed'"):
        GlueConfig(flow_mode="pulsed")
    slab, _ = slab_cell(world)
    with pytest.raises(InputError, match="target body 99 is not a body of the world"):
        Dispenser(world, GlueConfig(), target_bodies=[99], rng=rng)
    with pytest.raises(InputError, match="at least one body"):
        Dispenser(world, GlueConfig(), target_bodies=[], rng=rng)
    with pytest.raises(InputError, match="numpy.random.Generator"):
        Dispenser(world, GlueConfig(), target_bodies=[slab], rng=np.random.RandomState(0))
    disp = Dispenser(world, GlueConfig(), target_bodies=[slab], rng=rng)
    with pytest.raises(InputError, match="unit vector"):
        disp.step(1e-3, (0, 0, 30), (0, 0, -2), (0, 0, 0))
    with pytest.raises(InputError, match="shape \\(3,\\)"):
        disp.step(1e-3, (0, 0), DOWN, (0, 0, 0))
    with pytest.raises(InputError, match="finite"):
        disp.step(1e-3, (0, 0, float("nan")), DOWN, (0, 0, 0))
    disp.step(1e-3, (0, 0, 30), DOWN, (0, 0, 0))
    with pytest.raises(SimulationError, match="t_s=0.001 does not come after"):
        disp.step(1e-3, (0, 0, 30), DOWN, (0, 0, 0))
    disp.step(2e-3, (0, 0, 30), DOWN, (0, 0, 0))
    disp.finish()
    with pytest.raises(SimulationError, match="finished"):
        disp.step(3e-3, (0, 0, 30), DOWN, (0, 0, 0))
    with pytest.raises(SimulationError, match="finished already"):
        disp.finish()


# -- on a generated sole (if the sole module is there) --------------------------------------------
def test_glue_follows_a_generated_sole_glue_path(world, rng):
    sole_mod = pytest.importorskip("cell.sole")
    sole = sole_mod.make_sole(margin_mm=6.0)
    body = world.add_mesh(sole.vertices, sole.faces)
    path, normal = sole.glue_path, sole.glue_normal
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0, append=path[:1]),
                                                        axis=1))])
    speed, dt = 100.0, 1e-3
    closed = np.vstack([path, path[:1]])
    nozzle = closed + 10.0 * np.vstack([normal, normal[:1]])
    disp = Dispenser(world, GlueConfig(), target_bodies=[body], rng=rng,
                     duration_s=s[-1] / speed)
    for k in range(1, int(s[-1] / speed / dt) + 1):
        d = speed * k * dt
        p = np.array([np.interp(d, s, nozzle[:, j]) for j in range(3)])
        i = min(np.searchsorted(s, d, side="right") - 1, len(path) - 1)
        tangent = (closed[i + 1] - closed[i]) / (s[i + 1] - s[i])
        disp.step(k * dt, p, -normal[i], speed * tangent)
    dep = disp.finish()
    rep = measure_deposit(dep, path, surface_normals=normal, inward=sole.glue_inward)
    assert dep.missed_count == 0
    assert rep.coverage > 0.99 and rep.gaps_count <= 1
    assert abs(rep.offset_stats["mean"]) < 0.3


# -- dispensing physics: valve delays, flow lag, blob, commanded speed, pump saturation ----------
def run_profile(disp, legs, *, x0=-80.0, y=0.0, z=TOP + 10.0, dt=1e-3, measured_factor=1.0):
    """Move the nozzle along +x through ``legs`` [(speed mm/s, duration s), ...] of constant
    speed, dispensing every step (the velocity passed is ``measured_factor`` times the true one);
    returns (the x where each leg starts, the end time)."""
    x, t, starts = x0, 0.0, []
    for speed, duration in legs:
        starts.append(x)
        for _ in range(int(round(duration / dt))):
            t += dt
            x += speed * dt
            disp.step(t, (x, y, z), DOWN, (measured_factor * speed, 0.0, 0.0))
    return starts, t


def command(legs, dt=1e-3):
    """The commanded speed of ``legs`` as (t_s, speed_mm_s), one sample per step."""
    speed = np.concatenate([np.full(int(round(d / dt)), v) for v, d in legs])
    return np.arange(1, len(speed) + 1) * dt, speed


def test_valve_delays_shift_the_bead_start_by_speed_times_delay_and_leave_glue_at_the_end(world):
    slab, _ = slab_cell(world)
    legs = [(100.0, 1.0)]
    first, last = {}, {}
    for delay in (0.0, 20.0):
        cfg = GlueConfig(cone_half_angle_deg=0.0, orifice_diameter_mm=0.0,
                         valve_open_delay_ms=delay, valve_close_delay_ms=delay)
        disp = Dispenser(world, cfg, target_bodies=[slab], rng=np.random.default_rng(0))
        run_profile(disp, legs)
        end = disp.close_valve((20.0, 0.0, TOP + 10.0), DOWN)
        dep = disp.finish()
        first[delay], last[delay] = dep.points_mm[:, 0].min(), dep
        assert end == pytest.approx(1.0 + delay / 1e3)
    spacing = 100.0 * 0.1 / 150.0  # one droplet's travel at 100 mm/s: 0.067 mm
    assert first[20.0] - first[0.0] == pytest.approx(100.0 * 0.020, abs=spacing)
    # the valve closes 20 ms late: the nozzle, at rest at the end, lays 150 * 0.02 = 3 mm^3
    at_end = np.abs(last[20.0].points_mm[:, 0] - 20.0) < 1e-6
    assert at_end.sum() == pytest.approx(30, abs=1)
    assert last[20.0].emitted_count == pytest.approx(last[0.0].emitted_count, abs=1)


def test_flow_lag_widens_the_bead_after_a_slow_down_by_the_expected_volume(world):
    """Speed-synchronised flow on the commanded speed: 200 -> 50 mm/s at once; with a 30 ms lag
    the flow falls from 300 to 75 mm^3/s as 75 + 225 exp(-t / tau): (q1 - q2) tau more glue."""
    slab, _ = slab_cell(world)
    legs = [(200.0, 0.3), (50.0, 0.6)]
    after, near = {}, {}
    for lag in (0.0, 30.0):
        cfg = GlueConfig(cone_half_angle_deg=0.0, orifice_diameter_mm=0.0,
                         flow_mode="speed-synchronised", speed_signal="commanded",
                         flow_lag_ms=lag)
        disp = Dispenser(world, cfg, target_bodies=[slab], rng=np.random.default_rng(0),
                         command_speed=command(legs))
        starts, _ = run_profile(disp, legs)
        dep = disp.finish()
        emitted_after = dep.emit_times_s >= 0.3
        after[lag] = emitted_after.sum() * cfg.droplet_volume_mm3
        x = dep.points_mm[:, 0] - starts[1]
        near[lag] = np.count_nonzero((x > 0) & (x < 5.0)) * cfg.droplet_volume_mm3
    expected = (300.0 - 75.0) * 0.030 * (1.0 - math.exp(-0.6 / 0.030))  # 6.75 mm^3
    assert after[0.0] == pytest.approx(75.0 * 0.6, abs=0.15)
    assert after[30.0] - after[0.0] == pytest.approx(expected, abs=0.2)
    # and it lies right after the slow-down: the first 5 mm (100 ms, 3.3 tau) hold 96 % of it
    assert near[30.0] - near[0.0] == pytest.approx(expected * (1 - math.exp(-0.1 / 0.030)), abs=0.3)


def test_the_opening_blob_adds_the_volume_its_parameters_give(world):
    slab, _ = slab_cell(world)
    emitted = {}
    for peak in (0.0, 0.5):
        cfg = GlueConfig(cone_half_angle_deg=0.0, orifice_diameter_mm=0.0, blob_peak=peak,
                         blob_decay_ms=40.0)
        disp = Dispenser(world, cfg, target_bodies=[slab], rng=np.random.default_rng(0))
        run_profile(disp, [(100.0, 0.5)])
        dep = disp.finish()
        emitted[peak] = dep.emitted_volume_mm3
        if peak:
            extra = 0.5 * 150.0 * 0.040 * (1.0 - math.exp(-0.5 / 0.040))  # 3.0 mm^3
            assert dep.blob_volume_mm3 == pytest.approx(extra, rel=1e-9)
            # and it lies where the bead starts: the first 2 mm (20 ms) hold 3 mm^3 of flow and
            # 0.5 * 150 * 0.04 * (1 - exp(-20 / 40)) = 1.18 mm^3 of blob
            x = np.sort(dep.points_mm[:, 0])
            blob_2mm = 0.5 * 150.0 * 0.040 * (1.0 - math.exp(-0.5))
            assert np.searchsorted(x, x[0] + 2.0) == pytest.approx((3.0 + blob_2mm) / 0.1, abs=1.5)
    assert emitted[0.5] - emitted[0.0] == pytest.approx(extra, abs=0.1)


def test_synchronised_flow_follows_the_commanded_speed_not_the_measured_one(world):
    slab, _ = slab_cell(world)
    legs = [(100.0, 0.5)]
    got = {}
    for signal in SPEED_SIGNALS:
        cfg = GlueConfig(flow_mode="speed-synchronised", speed_signal=signal)
        disp = Dispenser(world, cfg, target_bodies=[slab], rng=np.random.default_rng(0),
                         command_speed=command(legs))
        run_profile(disp, legs, measured_factor=1.2)  # the measured speed reads 20 % high
        got[signal] = disp.finish().emitted_volume_mm3
    assert got["commanded"] == pytest.approx(1.5 * 50.0, abs=0.1)  # 1.5 mm^3/mm over 50 mm
    assert got["measured"] == pytest.approx(1.2 * 1.5 * 50.0, abs=0.1)
    with pytest.raises(InputError, match="needs the commanded speed"):
        Dispenser(world, GlueConfig(flow_mode="speed-synchronised", speed_signal="commanded"),
                  target_bodies=[slab], rng=np.random.default_rng(0))


def test_pump_saturation_is_counted_as_underdosed_length_and_missing_glue(world):
    """At 380 mm/s, synchronised flow capped at 3x nominal (100 mm/s) lays 3 / 3.8 of the glue:
    21 % less, over the whole 114 mm."""
    slab, _ = slab_cell(world)
    cfg = GlueConfig(flow_mode="speed-synchronised", nominal_speed_mm_s=100.0)
    disp = Dispenser(world, cfg, target_bodies=[slab], rng=np.random.default_rng(0))
    run_profile(disp, [(380.0, 0.3), (100.0, 0.2)])
    dep = disp.finish()
    assert dep.underdosed_length_mm == pytest.approx(380.0 * 0.3, rel=1e-9)
    assert dep.missing_volume_mm3 == pytest.approx(150.0 * 0.8 * 0.3, rel=1e-9)
    asked = 150.0 * (3.8 * 0.3 + 0.2)
    assert 1 - dep.emitted_volume_mm3 / asked == pytest.approx(36.0 / asked, abs=1e-3)


def test_presets_and_bad_physics_settings():
    assert GlueConfig().preset == "ideal" and GlueConfig().ideal
    real = GlueConfig(flow_mode="speed-synchronised").with_preset("realistic")
    assert real.preset == "realistic" and not real.ideal
    assert real.flow_mode == "speed-synchronised"  # the preset sets the physics only
    assert 10.0 <= real.valve_open_delay_ms <= 50.0 and 10.0 <= real.valve_close_delay_ms <= 50.0
    assert real.speed_signal == "commanded"
    assert GlueConfig(flow_lag_ms=5.0).preset is None
    with pytest.raises(InputError, match="glue preset must be one of"):
        GlueConfig().with_preset("sticky")
    for kwargs, match in [({"valve_open_delay_ms": -1.0}, "valve_open_delay_ms must be in"),
                          ({"flow_lag_ms": float("nan")}, "flow_lag_ms must be a finite"),
                          ({"blob_peak": 0.5}, "blob_decay_ms must be > 0 when blob_peak"),
                          ({"speed_signal": "guessed"}, "speed_signal must be one of")]:
        with pytest.raises(InputError, match=match):
            GlueConfig(**kwargs)
    # the particle budget counts the physics' extra glue: close delay, lag, blob
    base = expected_droplets(GlueConfig(), 1.0)
    more = expected_droplets(GlueConfig(valve_close_delay_ms=20.0, flow_lag_ms=30.0, blob_peak=1.0,
                                        blob_decay_ms=10.0), 1.0)
    assert more - base == math.ceil(1500 + 150 * 0.06 / 0.1 - 1e-9) - 1500
