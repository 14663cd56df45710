"""Where the arm starts a path: a multi-start IK search for the first configuration.

With no home pose in the robot profile, the first IK sample's seed decides the branch the whole
path is followed on: elbow up or down, the wrist flipped or not, a joint a turn away from
another solution. A home chosen by hand suits one arm in one station; this search suits any arm.
It draws nothing at random (its seeds are an unscrambled Halton sequence) and reads nothing but
the arm's kinematics, so a copy of a URDF gives the same start wherever the file is.

1. Seeds: the arm's reference pose (the URDF's zero, clipped into the limits) and ``n_seeds``
   points of a Halton sequence over the joint box.
2. Each seed is pulled onto the path's first TCP pose by damped least squares; the distinct
   configurations that get there are the candidate starts (a redundant arm's start is then
   moved along its null space toward mid-range: :func:`cell.ik.limit_pull`).
3. Each candidate follows the path at ``n_track`` samples, warm-started in order as the IK does;
   one that cannot (a sample out of reach from it, or a joint jump: a singularity or a change of
   branch) is dropped.
4. The others are scored along the path, each term in [0, 1]: the smallest joint-limit margin
   (a fraction of each joint's half range), the smallest singular-value ratio of the Jacobian
   (how far from a singularity; relative to the best candidate's), and the smallest clearance
   to the obstacles and to the arm itself (up to the warning distance, at ``n_collide`` of those
   samples: :class:`cell.collisions.Clearances`). A candidate whose path collides loses to any
   that does not; among the others the highest sum wins.

The seeds, then the candidates, are solved together (:func:`cell.ik._newton_batch`). Cost: 0.04 s
on ``benchmarks/bench_robot.py``'s task (24 seeds, 48 samples tracked, 12 checked for
collisions; 0.15 s with the batch in numpy).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .checks import check_int, check_points, check_rotations
from .errors import ReachError
from .world import to_m

if TYPE_CHECKING:
    from .arm import Arm
    from .collisions import Clearances

__all__ = ["StartPose", "find_start"]

logger = logging.getLogger(__name__)

_TOL_M, _TOL_RAD = 1e-5, 1e-4  # a candidate is on the path within 0.01 mm and 0.006 deg
_SAME_RAD = 0.05  # two candidates closer than this on every joint are one
_JUMP_RAD = 1.0  # a joint that moves more between two tracked samples changed branch


@dataclass(frozen=True)
class StartPose:
    """The start configuration found for a path, and how it scored.

    Attributes:
        q_rad: (dof,) the start configuration (it meets the path's first TCP pose).
        seeds: seeds tried.
        candidates: distinct configurations that met the first pose.
        feasible: candidates that followed the whole (subsampled) path.
        margin: the smallest joint-limit margin along the path, a fraction of the half range.
        singularity: the smallest singular-value ratio of the Jacobian along the path (0 at a
            singularity).
        clearance_mm: the smallest clearance found along the path, mm (None: nothing within the
            warning distance, or no obstacles were given).
        collides: whether the chosen start's path collides (every candidate's did).
    """

    q_rad: np.ndarray
    seeds: int
    candidates: int
    feasible: int
    margin: float
    singularity: float
    clearance_mm: float | None
    collides: bool

    def to_dict(self) -> dict:
        """JSON-ready figures (the ``start`` entry of the IK stage in ``summary.json``)."""
        return {"q_rad": self.q_rad.tolist(), "seeds": self.seeds, "candidates": self.candidates,
                "feasible": self.feasible, "margin": self.margin, "singularity": self.singularity,
                "clearance_mm": self.clearance_mm, "collides": self.collides}


_PRIMES = (2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37)


def halton(n: int, dim: int) -> np.ndarray:
    """The first ``n`` points of the unscrambled Halton sequence in [0, 1)^dim, from its second
    (the first is the corner 0): radical inverses in the first ``dim`` primes. (Written out:
    importing ``scipy.stats`` for ``qmc.Halton`` costs 0.7 s.)"""
    if dim > len(_PRIMES):
        raise ValueError(f"halton: at most {len(_PRIMES)} dimensions, got {dim}")
    out = np.zeros((n, dim))
    for j, base in enumerate(_PRIMES[:dim]):
        k = np.arange(1, n + 1)
        f = 1.0
        while k.any():
            f /= base
            out[:, j] += f * (k % base)
            k //= base
    return out


def _seeds(arm: Arm, n: int) -> np.ndarray:
    lo = np.where(np.isfinite(arm.lower_rad), arm.lower_rad, -math.pi)
    hi = np.where(np.isfinite(arm.upper_rad), arm.upper_rad, math.pi)
    return np.vstack([arm.reference_rad, lo + halton(n, arm.dof) * (hi - lo)])


def find_start(arm: Arm, positions_mm, rotations, *, clearances: Clearances | None = None,
               n_seeds: int = 24, n_track: int = 48, n_collide: int = 12) -> StartPose:
    """The start configuration for a TCP path: the best of a multi-start IK search.

    Args:
        arm: the arm.
        positions_mm: (N, 3) the path's TCP targets, world frame, mm.
        rotations: (N, 3, 3) their rotations, world frame.
        clearances: what to keep clear of (the stand, belt, part and the arm itself); None:
            every other body of the arm's world (the arm's mount as such).
        n_seeds: Halton seeds besides the reference pose.
        n_track: samples of the path each candidate follows.
        n_collide: of those, samples checked for collisions.

    Returns:
        StartPose.

    Raises:
        ReachError: no seed meets the first pose (``index`` 0, "out of reach"), or no candidate
            follows the path (``index`` the sample where the one that got farthest stopped;
            ``reason`` "out of reach" or "singular").
    """
    from .ik import (
        NULL_SPACE_SPEED,
        NULL_SPACE_TAU_S,
        _Kinematics,
        _newton_batch,
        limit_pull,
        singularity,
    )

    p = check_points(positions_mm, "positions_mm")
    r = check_rotations(rotations, len(p))
    check_int(n_seeds, "n_seeds", low=0)
    check_int(n_track, "n_track", low=2)
    check_int(n_collide, "n_collide", low=0)
    if clearances is None:
        clearances = _world_clearances(arm)
    kin = _Kinematics(arm)
    lo, hi = arm.lower_rad, arm.upper_rad
    p_m = to_m(p)

    relaxed = limit_pull(lo, hi) if arm.dof > 6 else None
    # 1-2: seeds pulled onto the first pose (all at once), duplicates merged
    seeds = _seeds(arm, n_seeds)
    # heavily damped from far away (robust across singularities), then to the tolerance
    q = _newton_batch(kin, p_m[0], r[0], seeds, lo, hi, 1e-3, 1e-2, 100, 1e-2, 0.2)[0]
    q, ep, eo, _ = _newton_batch(kin, p_m[0], r[0], q, lo, hi, _TOL_M, _TOL_RAD, 30, 1e-4, 0.2,
                                 relaxed, relax=200 if relaxed is not None else 0)
    starts: list[np.ndarray] = []
    for qk in q[(ep <= _TOL_M) & (eo <= _TOL_RAD)]:
        if not any(np.abs(qk - s).max() < _SAME_RAD for s in starts):
            starts.append(qk)
    if not starts:
        raise ReachError(f"sample 0 at ({p[0, 0]:.1f}, {p[0, 1]:.1f}, {p[0, 2]:.1f}) mm: out of "
                         f"reach: no IK solution from {len(seeds)} starts", index=0,
                         reason="out of reach")

    # 3: every candidate follows the path (all at once)
    track = np.unique(np.linspace(0, len(p) - 1, n_track).round().astype(int))
    # the posture relaxes per tracked sample as the IK's does at 1 kHz, within the same speed
    dt = (len(p) - 1) / max(len(track) - 1, 1) * 1e-3
    gain = min(1.0, dt / NULL_SPACE_TAU_S)
    pull = limit_pull(lo, hi, NULL_SPACE_SPEED * arm.velocity_limit * dt) if arm.dof > 6 else None
    span = np.where(np.isfinite(hi - lo), (hi - lo) / 2, np.inf)
    followed = np.empty((len(track), len(starts), arm.dof))
    followed[0] = starts
    alive = np.arange(len(starts))  # the candidates still on the path
    stops: list[tuple[int, str]] = []
    for n, i in enumerate(track[1:], start=1):
        q = followed[n - 1, alive]
        guess = np.clip(2 * q - followed[n - 2, alive], lo, hi) if n > 1 and pull is None else q
        qi, ep, eo, _ = _newton_batch(kin, p_m[i], r[i], guess, lo, hi, _TOL_M, _TOL_RAD, 50,
                                      1e-4, 0.2, pull, gain)
        missed = (ep > 10 * _TOL_M) | (eo > 10 * _TOL_RAD)
        ok = ~missed & (np.abs(qi - q).max(axis=1) <= _JUMP_RAD)
        stops += [(int(i), "out of reach" if m else "singular") for m in missed[~ok]]
        followed[n, alive[ok]] = qi[ok]
        alive = alive[ok]
        if not alive.size:
            break
    paths = [followed[:, c] for c in alive]
    if not paths:
        k, reason = max(stops)
        what = ("no IK solution continues there" if reason == "out of reach" else
                "the joints jump there (a singularity or a change of branch)")
        raise ReachError(f"sample {k} at ({p[k, 0]:.1f}, {p[k, 1]:.1f}, {p[k, 2]:.1f}) mm: "
                         f"{reason}: none of {len(starts)} start configurations follows the path "
                         f"beyond it: {what}", index=k, reason=reason)

    # 4: scores along the path, each term in [0, 1]
    margins = [float(np.clip((np.minimum(qs - lo, hi - qs) / span).min(), 0.0, 1.0))
               for qs in paths]
    conds = [float(singularity(kin.fk(qs)[2]).min()) for qs in paths]
    best_cond = max(conds) or 1.0
    order = sorted(range(len(paths)), key=lambda i: -(margins[i] + conds[i] / best_cond))
    clear: dict[int, float | None] = {}  # the candidates measured for collisions
    q_before = arm.joints()  # (measuring clearances moves the arm)
    for rank, i in enumerate(order):
        if rank >= 4 and any(not _collides(c) for c in clear.values()):
            break  # the best few are measured; more only while every one measured collides
        clear[i] = _clearance(clearances, paths[i], n_collide)
    warn = clearances.settings.warn_clearance_mm

    def rank_key(i: int) -> tuple:
        c = clear[i]
        room = 1.0 if c is None else max(c, 0.0) / warn
        return (not _collides(c), margins[i] + conds[i] / best_cond + room, -i)

    best = max(clear, key=rank_key)
    arm.set_joints(q_before)
    start = StartPose(paths[best][0].copy(), len(seeds), len(starts), len(paths), margins[best],
                      conds[best], clear[best], _collides(clear[best]))
    logger.info("start search: %d seeds, %d candidates, %d follow the path; margin %.2f, "
                "singularity %.3f, clearance %s mm", len(seeds), len(starts), len(paths),
                start.margin, start.singularity,
                "n/a" if start.clearance_mm is None else f"{start.clearance_mm:.1f}")
    return start


def _collides(clearance_mm: float | None) -> bool:
    return clearance_mm is not None and clearance_mm < 0


def _clearance(clearances: Clearances, path: np.ndarray, n: int) -> float | None:
    """The smallest clearance at ``n`` samples of a joint path (None: none within the warning
    distance)."""
    found: list[float] = []
    if n:
        for k in np.unique(np.linspace(0, len(path) - 1, min(n, len(path))).round().astype(int)):
            found += [v[0] for v in clearances.at(path[k]).values()]
    return min(found) if found else None


def _world_clearances(arm: Arm) -> Clearances:
    """Every other body of the arm's world, named ``body <id>`` (``stand`` for its mount)."""
    from .collisions import Clearances

    bodies = {("stand" if b == arm.mount else f"body {b}"): b for b in arm.world.bodies()
              if b != arm.body}
    return Clearances(arm, bodies, mount="stand" if arm.mount is not None else None)

