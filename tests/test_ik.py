"""IK along a trajectory: residuals, limits, slow-down, failures named by sample, PyBullet's IK."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from robot_cases import KUKA, LAYOUT, PANDA, XARM, rim_loop, solved_rim

from cell.arm import fk_yourdfpy
from cell.errors import InputError, OutputExistsError, ReachError
from cell.ik import solve_ik
from cell.io import read_csv
from cell.toolframes import tool_rotations
from cell.world import World


@pytest.fixture(scope="module")
def station():
    """The default station in DIRECT mode and the synthetic rim solved once (nozzle down)."""
    with World() as w:
        arm, jt = solved_rim(w)
        yield w, arm, jt


def test_ik_along_the_rim_meets_residuals_and_limits(station):
    _, arm, jt = station
    assert len(jt.t_s) > 7000  # 1 kHz over the ~720 mm loop
    assert jt.position_residual_mm.max() <= 0.05
    assert jt.orientation_residual_deg.max() <= 0.1
    assert np.all(jt.q_rad >= arm.lower_rad) and np.all(jt.q_rad <= arm.upper_rad)
    assert jt.velocity_ratio <= 1.0 and jt.slowdown == 1.0 and not jt.slowed
    # the independent model agrees that the joints put the nozzle where it was asked
    p, r = fk_yourdfpy(arm, jt.q_rad[::250])
    assert np.linalg.norm(p - jt.tcp_mm[::250], axis=1).max() <= 0.05
    np.testing.assert_allclose(r[:, :, 2], np.tile([0, 0, -1.0], (len(r), 1)), atol=1e-4)


def test_station_reaches_a_larger_sole_tilted_with_margin(station):
    _, arm, _ = station
    pts, tan, nrm = rim_loop(a=175.0, b=82.5, n=120)  # 60 mm larger than the paper's sole
    phase = np.arange(0.0, 120.0, 0.25)
    rot = tool_rotations(nrm, tan, phase, tilt_deg=20, lead_deg=10)
    pos = np.column_stack([np.interp(phase, np.arange(121), np.append(pts[:, k], pts[0, k]))
                           for k in range(3)]) + [0.0, 0.0, 10.0]
    p_w, r_w = LAYOUT.sole_to_world(pos, rot)
    jt = solve_ik(arm, p_w, r_w, t_s=phase * 0.05)
    assert jt.position_residual_mm.max() <= 0.05 and jt.orientation_residual_deg.max() <= 0.1
    assert np.linalg.norm(p_w - arm.shoulder_mm, axis=1).max() < 0.75 * arm.reach_mm


def test_too_fast_trajectory_is_slowed_by_the_factor_needed(station):
    _, arm, jt = station
    fast = dict(t_s=jt.t_s / 10)
    only = solve_ik(arm, jt.tcp_mm, jt.tcp_rot, slow_down=False, **fast)
    assert only.slowdown > 1.05 and not only.slowed
    assert only.velocity_ratio == pytest.approx(only.slowdown)
    slowed = solve_ik(arm, jt.tcp_mm, jt.tcp_rot, **fast)
    assert slowed.slowed and slowed.slowdown == pytest.approx(only.slowdown / 0.99, rel=1e-9)
    assert slowed.velocity_ratio <= 1.0
    assert slowed.duration == pytest.approx(fast["t_s"][-1] * slowed.slowdown, abs=1e-3)
    assert slowed.position_residual_mm.max() <= 0.05
    with pytest.raises(ReachError, match=r"sample \d+: joint 'joint\d' would turn at .* "
                                         r"singularity or the IK changed branch") as exc:
        solve_ik(arm, jt.tcp_mm, jt.tcp_rot, max_slowdown=1.1, **fast)
    assert exc.value.reason == "joint velocity"


def test_ik_stops_at_the_sample_that_leaves_the_workspace(station):
    _, arm, jt = station
    p = jt.tcp_mm[:600].copy()
    p[300:] = np.linspace(p[299], [800.0, 450.0, 25.0], 300)  # across the belt, away from the arm
    # from the start the arm had for the loop, and searching its own start (which already sees
    # that no start follows this path to its end)
    for q0 in (jt.q_rad[0], None):
        with pytest.raises(ReachError, match=r"sample \d+ at .*out of reach: .*no IK solution"
                           r" continues") as exc:
            solve_ik(arm, p, jt.tcp_rot[:600], q0=q0)
        assert 300 < exc.value.index < 600 and exc.value.reason == "out of reach"
        assert np.linalg.norm(p[exc.value.index] - p[299]) > 100


def test_ik_names_a_joint_held_at_its_limit(station):
    _, arm, jt = station
    tight = dataclasses.replace(arm, lower_rad=np.r_[-0.05, arm.lower_rad[1:]],
                                upper_rad=np.r_[0.05, arm.upper_rad[1:]])
    with pytest.raises(ReachError, match=r"joint limit: 'joint0' is held at its (lower|upper) "
                                         r"limit") as exc:
        solve_ik(tight, jt.tcp_mm[::20], jt.tcp_rot[::20], q0=np.r_[0.0, jt.q_rad[0, 1:]])
    assert exc.value.reason == "joint limit"


def test_bad_ik_input_is_rejected(station):
    _, arm, jt = station
    with pytest.raises(InputError, match=r"rotations of shape \(10, 3, 3\)"):
        solve_ik(arm, jt.tcp_mm[:10], jt.tcp_rot[:9])
    with pytest.raises(InputError, match="sample 5 does not"):
        solve_ik(arm, jt.tcp_mm[:10], jt.tcp_rot[:10], t_s=np.r_[np.arange(5.0), np.arange(5.0)])
    with pytest.raises(InputError, match="method must be one of 'dls', 'pybullet'; got 'ccd'"):
        solve_ik(arm, jt.tcp_mm[:10], jt.tcp_rot[:10], method="ccd")


def test_pybullet_ik_meets_the_same_residuals(station):
    _, arm, jt = station
    pb_jt = solve_ik(arm, jt.tcp_mm[:1500], jt.tcp_rot[:1500], method="pybullet")
    assert pb_jt.position_residual_mm.max() <= 0.05
    assert pb_jt.orientation_residual_deg.max() <= 0.1
    np.testing.assert_allclose(pb_jt.q_rad, jt.q_rad[:1500], atol=1e-4)  # same branch


def test_joint_csv_names_the_urdf_joints_and_no_clobber(station, tmp_path):
    _, arm, jt = station
    path = jt.to_csv(tmp_path / "joints.csv")
    names = arm.joint_names
    cols = read_csv(path, ["t_s"] + [f"{n}_rad{u}" for n in names for u in ("", "_s", "_s2")])
    assert list(cols) == jt.columns()
    np.testing.assert_allclose(cols[f"{names[5]}_rad"], jt.q_rad[:, 5], atol=1e-9)
    # without exact derivatives the CSV carries finite differences of the joint values
    np.testing.assert_allclose(cols[f"{names[5]}_rad_s"], jt.velocities()[:, 5], atol=1e-8)
    with pytest.raises(OutputExistsError):
        jt.to_csv(path)


@pytest.mark.parametrize("urdf, tool, offset", [
    (None, "tcp", (0.0, 0.0, 0.0)), (KUKA, "lbr_iiwa_link_7", (0.0, 0.0, 150.0)),
    (XARM, "link6", (0.0, 0.0, 100.0)), (PANDA, "panda_hand", (0.0, 0.0, 150.0))])
def test_batched_fk_is_pybullets_fk(urdf, tool, offset):
    # the numpy FK and Jacobian behind the batched IK and tcp_residuals against yourdfpy's and
    # PyBullet's, on a turned base; the Jacobians against central differences of the FK
    import warnings

    from cell.ik import _Kinematics
    from cell.station import CellLayout, load_station

    layout = CellLayout(base_position_mm=(800.0, -500.0, 0.0),
                        base_orientation_xyzw=(0.0, 0.0, 0.3826834, 0.9238795))
    with World() as w, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # placeholder inertias: not what this test is about
        arm = load_station(w, layout, urdf, tool, tcp_offset_mm=offset, tcp_rpy_deg=(10, 20, 30))
        kin = _Kinematics(arm)
        lo = np.where(np.isfinite(arm.lower_rad), arm.lower_rad, -3.0)
        hi = np.where(np.isfinite(arm.upper_rad), arm.upper_rad, 3.0)
        q = np.random.default_rng(0).uniform(lo, hi, size=(300, arm.dof))
        before = arm.joints()
        p, r = kin.poses(q)
        assert np.array_equal(arm.joints(), before)  # the arm is left where it was
        for k in range(len(q)):
            pk, rk = kin.pose(q[k])
            # PyBullet turns joints in single precision: 0.1 um seen
            assert np.abs(p[k] - pk).max() < 2e-6 and np.abs(r[k] - rk).max() < 3e-6
        # the URDF's chain in double precision: yourdfpy's FK to 1e-9 um (seen)
        p_ref, r_ref = fk_yourdfpy(arm, q[:50])
        assert np.abs(p[:50] * 1e3 - p_ref).max() < 1e-9 and np.abs(r[:50] - r_ref).max() < 1e-12
        _, _, jac = kin.fk(q[:20])
        eps = 1e-6
        for k in range(20):
            steps = np.eye(arm.dof) * eps
            fd = (kin.poses(q[k] + steps)[0] - kin.poses(q[k] - steps)[0]).T / (2 * eps)
            assert np.abs(jac[k, :3] - fd).max() < 1e-8  # m/rad; 2e-10 seen
            # PyBullet's at the same point (single precision: 3e-7 seen); it was 0.02-0.04 m/rad
            # off for the KUKA and the Panda while the TCP was given in the centre-of-mass frame
            assert np.abs(jac[k] - kin.jacobian(q[k])).max() < 2e-6


def test_batched_newton_takes_each_row_where_the_single_one_does():
    # _newton_batch on 200 seeds 0.05 rad off known solutions meets every pose; a row alone
    # converges to the same joints as the batch (rows do not interact)
    from cell.ik import _Kinematics, _newton_batch
    from cell.station import CellLayout, load_station

    with World() as w:
        arm = load_station(w, CellLayout(), None, "tcp")
        kin = _Kinematics(arm)
        lo, hi = arm.lower_rad, arm.upper_rad
        q = np.random.default_rng(1).uniform(0.5 * lo, 0.5 * hi, size=(200, arm.dof))
        p, r = kin.poses(q)
        seeds = q + 0.05
        qb, ep, eo, iters = _newton_batch(kin, p, r, seeds, lo, hi, 1e-7, 1e-6, 20, 1e-4, 0.2)
        assert ep.max() <= 1e-7 and eo.max() <= 1e-6 and 2 <= iters.max() <= 20
        # the nearby solution, not another branch, away from singularities
        sv = np.linalg.svd(kin.fk(q)[2], compute_uv=False)
        regular = sv[:, -1] / sv[:, 0] > 0.02
        assert regular.sum() > 100 and np.abs(qb - q)[regular].max() < 1e-5
        q7, ep7, _, it7 = _newton_batch(kin, p[7], r[7], seeds[7:8], lo, hi, 1e-7, 1e-6, 20,
                                        1e-4, 0.2)
        assert np.array_equal(q7[0], qb[7]) and ep7[0] == ep[7] and it7[0] == iters[7]
