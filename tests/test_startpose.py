"""The start configuration found by a multi-start IK search: on the path, with margin,
deterministic, the same for a copy of the URDF, collision-free when one is, failures named."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from robot_cases import LAYOUT, rim_loop, sample_loop

from cell.arm import DEFAULT_URDF, fk
from cell.collisions import Clearances
from cell.errors import ReachError
from cell.ik import solve_ik
from cell.startpose import find_start, halton
from cell.station import load_station
from cell.toolframes import nozzle_down
from cell.world import World


@pytest.fixture(scope="module")
def rim():
    """The synthetic rim at 1 kHz, nozzle down, in the world frame at the station."""
    t, pos, _ = sample_loop(rim_loop()[0])
    return (t, *LAYOUT.sole_to_world(pos, nozzle_down(len(pos))))


def test_halton_is_the_radical_inverse_sequence():
    np.testing.assert_allclose(halton(4, 2), [[1 / 2, 1 / 3], [1 / 4, 2 / 3], [3 / 4, 1 / 9],
                                             [1 / 8, 4 / 9]], atol=1e-15)
    with pytest.raises(ValueError, match="at most 12 dimensions"):
        halton(3, 13)


def test_the_start_meets_the_first_pose_with_margin_and_is_found_again(world, rim):
    _, p, r = rim
    arm = load_station(world)
    start = find_start(arm, p, r)
    tip, rot = fk(arm, start.q_rad)
    assert np.linalg.norm(tip[0] - p[0]) < 0.01 and np.abs(rot[0] - r[0]).max() < 1e-4
    assert start.candidates >= 4 and 1 <= start.feasible <= start.candidates  # IK branches
    assert start.margin > 0.25 and start.singularity > 0.05 and not start.collides
    assert np.array_equal(find_start(arm, p, r).q_rad, start.q_rad)  # nothing random


def test_a_copy_of_the_urdf_gives_byte_identical_joints(tmp_path, rim):
    t, p, r = rim
    copy = tmp_path / "robots" / "indy.urdf"
    copy.parent.mkdir()
    shutil.copy(DEFAULT_URDF, copy)
    joints = []
    for urdf in (DEFAULT_URDF, copy):
        with World() as w:
            arm = load_station(w, LAYOUT, urdf)
            joints.append(solve_ik(arm, p[::4], r[::4], t_s=t[::4]).to_csv(tmp_path / f"{len(joints)}.csv"))
    assert joints[0].read_bytes() == joints[1].read_bytes()


def test_a_start_whose_path_collides_loses_to_one_that_does_not(world, rim):
    _, p, r = rim
    arm = load_station(world)
    first = find_start(arm, p, r)
    # a 30 mm box where the first start's forearm is: its path now runs through the box
    arm.set_joints(first.q_rad)
    forearm = {j.link_name: j.index for j in world.joint_infos(arm.body)}["link4"]
    box = world.add_box((30.0, 30.0, 30.0), np.mean(world.aabb(arm.body, forearm), axis=0))
    scene = Clearances(arm, {"stand": arm.mount, "box": box}, mount="stand")
    assert scene.at(first.q_rad)["box"][0] < 0
    other = find_start(arm, p, r, clearances=scene)
    assert not other.collides and np.abs(other.q_rad - first.q_rad).max() > 1.0
    assert other.margin < first.margin  # it won on being clear, not on its margin


def test_no_start_for_a_path_out_of_reach_names_the_sample(world, rim):
    _, p, r = rim
    arm = load_station(world)
    far = p[:200] + [0.0, 900.0, 0.0]  # beyond the belt's far side, inside the reach sphere
    with pytest.raises(ReachError, match=r"sample 0 at .* out of reach: no IK solution from 25 "
                                         r"starts") as exc:
        find_start(arm, far, r[:200])
    assert exc.value.index == 0 and exc.value.reason == "out of reach"
