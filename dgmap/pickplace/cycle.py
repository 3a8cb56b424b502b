"""One arm's pick-and-place cycle as a state machine, and the grasps it runs on.

A cycle (after Ha et al.'s demo) is a list of phases::

    plan  approach      the planner drives the arm to the pregrasp point's IK pose (loose tolerance)
    move  pregrasp      scripted joint move to the exact top-down pregrasp (the grasp 0.10 m higher)
    move  grasp         scripted joint move down to the grasp
    grip  close         the fingers close (a few steps), then the object is attached
    move  lift          0.3 m up (0.2 or 0.1 where the arm cannot reach so high)
    plan  to the tote   the planner drives the arm to the dump point's IK pose (loose tolerance)
    move  dump          scripted joint move to the exact top-down dump pose, then 0.05 m lower
    grip  open          the object is released, the fingers open
    move  raise         0.05 m up, then home
    done

Planner targets are made like the training goals: the pose of position-only IK of the point,
seeded at home (Ha et al.'s generator keeps to that IK branch). All targets are for the EE (Ha et
al.'s ``ee_link``), which lies :data:`dgmap.pickplace.assets.GRASP_PAST_EE` behind the grasp
point along the tool axis; a full-pose target turns the flange's top-down frame into the EE's
(:func:`top_down_ee_rotation`). A scripted phase is a straight joint-space line at the
world's step bound; its next segment enters the search as that arm's only candidate.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dgmap.errors import DgmapError
from dgmap.pickplace import assets
from dgmap.pickplace.scene import Placement
from dgmap.planner.loop import joint_line
from dgmap.world import collision, kinematics, ur5

PREGRASP_BACKOFF = 0.10
LIFT = 0.30
LIFTS = (LIFT, 0.20, 0.10)
"""Lifts tried in turn: a tall object grasped near its top is lifted as far as the arm reaches."""
LOWER = 0.05
GRIP_STEPS = 5
"""Control steps the fingers take to close or open."""
DUMP_HEIGHT = 0.5
"""Height of the grasp point over the tote when the object is released (Ha et al.'s dump poses)."""


class GraspError(DgmapError):
    pass


def top_down_rotation(theta: float) -> np.ndarray:
    """The tool frame pointing down (z = -world z) with its closing axis x along ``theta``."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


def top_down_ee_rotation(theta: float) -> np.ndarray:
    """The EE frame (``ee_link``) of a flange at :func:`top_down_rotation` ``(theta)``."""
    return top_down_rotation(theta) @ ur5.EE_ROTATION


def ee_point(grasp_point: np.ndarray) -> np.ndarray:
    """The EE point of a top-down tool whose grasp point is ``grasp_point`` (the EE lies above it)."""
    return np.asarray(grasp_point, dtype=np.float64) + np.array([0.0, 0.0, assets.GRASP_PAST_EE])


@dataclass(frozen=True)
class Grasp:
    """A top-down antipodal grasp: the grasp point, the closing direction ``theta`` in the floor
    plane, the opening before closing and the gap when closed on the object."""

    point: np.ndarray
    theta: float
    opening: float
    width: float


def grasp_candidates(p: Placement, yaws: int = 4) -> list[Grasp]:
    """Top-down antipodal grasps of a stand-in from its geometry: across each horizontal side of
    a box (or cap) that fits the gripper, or across a cylinder at ``yaws`` directions; both
    finger orders (theta and theta + pi). The grasp point is 1 cm below the grasped part's top,
    but never below :data:`dgmap.pickplace.assets.LOWEST_GRASP` (the capsules covering the
    end-effector box then stay 5 mm above the floor)."""
    spec = p.spec
    if spec.cap:
        part_shape, width_x, width_y, top = "cylinder", spec.cap[0], spec.cap[0], spec.height
    else:
        part_shape, width_x, width_y, top = spec.shape, spec.size[0], spec.size[1], spec.size[2]
    z = max(top - 0.01, assets.LOWEST_GRASP)
    limit = assets.MAX_OPENING - 2 * assets.CLEARANCE
    sides = []
    if part_shape == "box":
        sides = [(p.yaw, width_x), (p.yaw + np.pi / 2, width_y)]
    else:
        sides = [(p.yaw + k * np.pi / yaws, width_x) for k in range(yaws)]
    point = np.array([p.xy[0], p.xy[1], z])
    out = []
    for theta, width in sides:
        if width > limit:
            continue
        for flip in (0.0, np.pi):
            out.append(Grasp(point, float(np.mod(theta + flip, 2 * np.pi)),
                             width + 2 * assets.CLEARANCE, width))
    return out


def _pan_home(point: np.ndarray, base_pose: np.ndarray) -> np.ndarray:
    """Home turned about the base so that its EE faces ``point``."""
    local = kinematics.transform_points(kinematics.invert_pose(base_pose), point[None])[0]
    home = kinematics.transform_points(kinematics.invert_pose(base_pose),
                                       kinematics.ee_pose(ur5.HOME, base_pose)[None, :3])[0]
    q = ur5.HOME.copy()
    q[0] += np.arctan2(local[1], local[0]) - np.arctan2(home[1], home[0])
    q[0] = (q[0] + np.pi) % (2 * np.pi) - np.pi
    return q


def ik(point: np.ndarray, base_pose: np.ndarray, seed: np.ndarray | None,
       rotation: np.ndarray | None = None) -> np.ndarray | None:
    """The configuration putting the EE point at ``point`` (with ``rotation`` if given) from
    ``seed`` (home if None), or None when IK fails or leaves the joint limits (see
    :func:`ik_many`)."""
    point = np.asarray(point, dtype=np.float64)
    if rotation is None:
        q, ok = kinematics.solve_ik(point, base_pose, q0=seed, iters=300)
        return q if ok and (np.abs(q) <= ur5.JOINT_LIMITS).all() else None
    first = ur5.HOME if seed is None else seed
    q = ik_many(point[None], base_pose, np.asarray(first, dtype=np.float64)[None], rotation[None])[0]
    return None if np.isnan(q).any() else q


def ik_many(points: np.ndarray, base_pose: np.ndarray, seeds: np.ndarray,
            rotations: np.ndarray) -> np.ndarray:
    """Full-pose IK of ``n`` targets at once: points ``(n, 3)``, rotations ``(n, 3, 3)``, seeds
    ``(n, 6)``; ``(n, 6)`` with NaN rows where none is found within the joint limits. A pose the
    seed does not reach (DLS stalls at the elbow's singularity) is tried from the seed with
    home's wrist and from home turned towards the point too; the solution nearest the seed wins."""
    n = len(points)
    wrist = seeds.copy()
    wrist[:, 3:] = ur5.HOME[3:]
    turned = np.stack([_pan_home(pt, base_pose) for pt in points])
    q0 = np.concatenate([seeds, wrist, turned])                                   # (3n, 6)
    quats = np.tile(kinematics.matrix_to_quat(rotations), (3, 1))
    q, ok = kinematics.solve_ik(np.tile(points, (3, 1)), base_pose, q0=q0, target_quat=quats,
                                iters=500)
    ok &= (np.abs(q) <= ur5.JOINT_LIMITS).all(-1)
    dist = np.where(ok, np.abs(q - np.tile(seeds, (3, 1))).sum(-1), np.inf).reshape(3, n)
    pick = np.argmin(dist, axis=0)
    out = q.reshape(3, n, 6)[pick, np.arange(n)]
    out[~np.isfinite(dist.min(0))] = np.nan
    return out


def solo_free(path: np.ndarray, base_pose: np.ndarray, step: float) -> bool:
    """Is the straight joint motion through ``path`` ``(K, 6)`` clear of the arm itself and the
    floor (densified at the step bound, checked continuously)?"""
    dense = [path[0]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, int(np.ceil(np.abs(b - a).max() / step)))
        dense += [a + (b - a) * (k / n) for k in range(1, n + 1)]
    states = np.array(dense)
    if len(states) < 2:
        states = np.concatenate([states, states])
    return collision.first_motion_collision(states[None], base_pose[None]) is None


@dataclass
class Phase:
    kind: str
    """'plan', 'move', 'grip' or 'done'."""
    label: str
    q: np.ndarray | None = None
    """plan: the target configuration (its EE pose is the planner's target); move: the end."""
    close: bool = False
    """grip: close and attach (True) or detach and open (False)."""
    obj: int = 0
    """The object this phase's cycle bins (its index in the trial's placements)."""
    cycle: int = 0
    """Which of the arm's cycles the phase belongs to (0 for its first object)."""


def cycle_phases(base_pose: np.ndarray, placement: Placement, dump_xy,
                 step: float) -> tuple[list[Phase], Grasp]:
    """The phases of one arm's cycle for ``placement``: grasps and IK solved, every scripted
    motion checked clear of the arm itself and the floor. GraspError when no grasp works."""
    base_pose = np.asarray(base_pose, dtype=np.float64)
    grasps = grasp_candidates(placement)
    if not grasps:
        raise GraspError(f"{placement.name} is wider than the gripper opens everywhere")
    # Every candidate shares the grasp point: one approach target, then each stage's IK for all
    # candidates in one batch.
    point = grasps[0].point
    pre_point = ee_point(point + np.array([0, 0, PREGRASP_BACKOFF]))
    approach = ik(pre_point, base_pose, None)
    if approach is None:
        raise GraspError(f"no IK for the approach to {placement.name} at {placement.xy}")
    rots = np.stack([top_down_ee_rotation(g.theta) for g in grasps])
    n = len(grasps)
    stages = [np.broadcast_to(approach, (n, 6))]
    for target in (pre_point, ee_point(point)):
        seeds = np.nan_to_num(stages[-1], nan=0.0)
        stages.append(ik_many(np.broadcast_to(target, (n, 3)).copy(), base_pose, seeds.copy(), rots))
    # Lift LIFT, or less where a tall object's grasp point is too high for the arm to lift it so far.
    seeds = np.nan_to_num(stages[-1], nan=0.0)
    lifted = np.full((n, 6), np.nan)
    for rise in LIFTS:
        todo = np.isnan(lifted).any(-1)
        if todo.any():
            target = np.broadcast_to(ee_point(point + np.array([0, 0, rise])), (int(todo.sum()), 3))
            lifted[todo] = ik_many(target.copy(), base_pose, seeds[todo].copy(), rots[todo])
    stages.append(lifted)
    best = None
    for k, g in enumerate(grasps):
        path = np.stack([s[k] for s in stages])
        if np.isnan(path).any():
            continue
        # The position-only approach pose leaves the wrist where IK put it; turning it straight to
        # top-down can sweep the end-effector box through the forearm. Then the planner drives the
        # arm to the top-down pregrasp itself.
        for first in (path[0], path[1]):
            legs = np.concatenate([first[None], path[1:]])
            if solo_free(legs, base_pose, step):
                cost = np.abs(path[1] - first).sum()
                if best is None or cost < best[0]:
                    best = (cost, g, *legs)
                break
    if best is None:
        raise GraspError(f"no top-down grasp of {placement.name} at {placement.xy} works from the "
                         f"arm at {base_pose[:3].round(2).tolist()} ({n} candidates)")
    _, g, approach, pre, grasp, lift = best
    dump_point = ee_point(np.array([dump_xy[0], dump_xy[1], DUMP_HEIGHT]))
    to_tote = ik(dump_point, base_pose, None)
    if to_tote is None:
        raise GraspError(f"no IK for the dump point over {tuple(dump_xy)}")
    rots = np.stack([top_down_ee_rotation(k * np.pi / 4) for k in range(8)])
    dump = ik_many(np.tile(dump_point, (8, 1)), base_pose, np.tile(to_tote, (8, 1)), rots)
    low = ik_many(np.tile(dump_point - np.array([0, 0, LOWER]), (8, 1)), base_pose,
                  np.nan_to_num(dump, nan=0.0), rots)
    options = []
    for d, lo in zip(dump, low):
        if np.isnan(d).any() or np.isnan(lo).any():
            continue
        # as for the approach: straight from the position-only pose, or the planner goes top-down
        for first in (to_tote, d):
            if solo_free(np.stack([first, d, lo, d, ur5.HOME]), base_pose, step):
                options.append((np.abs(d - to_tote).sum() + 10.0 * (first is d), first, d, lo))
                break
    if not options:
        raise GraspError(f"no top-down dump pose over {tuple(dump_xy)} from the arm at "
                         f"{base_pose[:3].round(2).tolist()}")
    _, to_tote, dump, low = min(options, key=lambda o: o[0])
    return [
        Phase("plan", "approach", approach), Phase("move", "pregrasp", pre),
        Phase("move", "grasp", grasp), Phase("grip", "close", close=True),
        Phase("move", "lift", lift), Phase("plan", "to the tote", to_tote),
        Phase("move", "dump", dump), Phase("move", "lower", low), Phase("grip", "open"),
        Phase("move", "raise", dump), Phase("move", "home", ur5.HOME.copy()), Phase("done", "done"),
    ], g


def arm_phases(base_pose: np.ndarray, placements: list[Placement], objects: list[int], dumps,
               step: float) -> tuple[list[Phase], list[Grasp]]:
    """The phases of one arm's cycles, one per object of ``placements`` in turn (their indices in
    the trial: ``objects``; their dump points ``dumps``), each from home to home
    (:func:`cycle_phases`), with one ``done`` at the end; and each cycle's grasp. GraspError
    when an object has no grasp that works."""
    phases, grasps = [], []
    for k, (p, obj, dump_xy) in enumerate(zip(placements, objects, dumps)):
        own, grasp = cycle_phases(base_pose, p, dump_xy, step)
        phases += [Phase(ph.kind, ph.label, ph.q, ph.close, obj, k) for ph in own[:-1]]
        grasps.append(grasp)
    return phases + [Phase("done", "done", obj=objects[-1], cycle=len(objects) - 1)], grasps


@dataclass
class Cycle:
    """One arm's progress through its phases (one cycle per object, :func:`arm_phases`)."""

    arm: int
    phases: list[Phase]
    grasps: list[Grasp]
    index: int = 0
    grip_steps: int = 0
    log: list[tuple[int, str]] = field(default_factory=list)
    """(world step, phase label) at every phase start."""

    def __post_init__(self):
        # per cycle, the indices of its closing and of its opening phase
        self.grips = [(next(k for k, p in enumerate(self.phases)
                            if p.kind == "grip" and p.close and p.cycle == c),
                       next(k for k, p in enumerate(self.phases)
                            if p.kind == "grip" and not p.close and p.cycle == c))
                      for c in range(len(self.grasps))]

    @property
    def phase(self) -> Phase:
        return self.phases[self.index]

    @property
    def grasp(self) -> Grasp:
        """The grasp of the cycle the arm is in."""
        return self.grasps[self.phase.cycle]

    @property
    def target_q(self) -> np.ndarray:
        """The configuration the arm's current phase ends at: a planner or scripted phase's own,
        the last move's while the fingers move, home once done. What the search is told is the
        arm's target, whichever kind of phase it is in."""
        for ph in self.phases[self.index::-1]:
            if ph.q is not None:
                return ph.q
        raise ValueError(f"arm {self.arm}: no phase up to {self.index} has a configuration")

    @property
    def done(self) -> bool:
        return self.phase.kind == "done"

    @property
    def planned(self) -> bool:
        """Is the arm in a planner phase (its motion chosen by the planner)?"""
        return self.phase.kind == "plan"

    def segment(self, q: np.ndarray, horizon: int, step: float) -> np.ndarray:
        """The next ``horizon`` scripted actions ``(horizon, 6)`` from ``q`` (zeros past the
        phase's end; zeros while the fingers move or when done)."""
        if self.phase.kind != "move":
            return np.zeros((horizon, 6))
        return joint_line(q, self.phase.q, horizon, step)

    def advance(self, q: np.ndarray, at_target: bool, step: int) -> str | None:
        """After a control step: move on when the phase is over. Returns the event to apply to
        the scene ('attach', 'detach') or None; the gripper's opening is :meth:`opening`."""
        event = None
        ph = self.phase
        if ph.kind == "plan":
            over = at_target
        elif ph.kind == "move":
            over = np.abs(ph.q - q).max() < 1e-9
        elif ph.kind == "grip":
            self.grip_steps += 1
            over = self.grip_steps >= GRIP_STEPS
            if over:
                event = "attach" if ph.close else None
        else:
            return None
        if over:
            if ph.kind == "grip":
                self.grip_steps = 0
            self.index += 1
            self.log.append((step, self.phase.label))
            if self.phase.kind == "grip" and not self.phase.close:
                event = "detach"  # release at once, then the fingers open
        return event

    def opening(self) -> float:
        """The finger gap now: open before the grasp, closing on the object, holding it, and
        opening again from the release."""
        ph = self.phase
        held_from, released = self.grips[ph.cycle]
        frac = self.grip_steps / GRIP_STEPS
        if ph.kind == "grip" and ph.close:
            return self.grasp.opening + (self.grasp.width - self.grasp.opening) * frac
        if ph.kind == "grip":
            return self.grasp.width + (assets.MAX_OPENING - self.grasp.width) * frac
        if held_from < self.index < released:
            return self.grasp.width
        return self.grasp.opening if self.index < held_from else assets.MAX_OPENING
