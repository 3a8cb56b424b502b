"""The multi-arm world: N UR5 arms of one task, stepped by delta-joint actions at 20 Hz.

Two dynamics modes:

* ``kinematic`` (default): each joint moves by the action clipped to +-``max_joint_step``
  (0.02 rad per step, 0.4 rad/s: a straight reach of a benchmark task takes a median of 63
  steps, 33 to 113 for the middle 80%, of the 400 allowed; ``python -m dgmap.world.tasks --reach``).
* ``position_control`` (Ha et al.): the clipped action sets PyBullet POSITION_CONTROL targets,
  then 12 physics sub-steps at 240 Hz; collisions are checked at every sub-step.

Criteria (the paper's): an arm is at its target within 0.03 m and 0.1 rad; success is the first
step at which all arms are at their targets together; any self, ground or arm-arm contact
(margin 0) is a collision, at a state **or on the way between two states** (the straight joint
motion of a step, or of a physics sub-step, is checked continuously:
:func:`dgmap.world.collision.first_motion_collision`). Collision checks use the capsule checker of
:mod:`dgmap.world.collision`, whose capsules hold the real UR5's meshes (:mod:`dgmap.world.ur5_mesh`);
:meth:`World.recheck` replays the trajectory's states through PyBullet's own queries on the
real meshes.

A start in contact under the capsules (a foreign file's: the kit's generator refuses such
starts) leaves its contacts **standing** (:attr:`World.standing`): each may not deepen (its
surface distance, at 8 points along every motion, stays at or above where it started) until it
is clear at a motion's end, when the usual rules take it back. :func:`dgmap.planner.run_episode`
plans from such a start only when the real meshes find it clear, and judges the episode by them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as pb

from dgmap.world import collision, kinematics, observation, sim, ur5
from dgmap.world.config import DYNAMICS, WorldConfig  # noqa: F401  (env's users import it from here too)
from dgmap.world.tasks import Task
CONTROL_HZ = 20
PHYSICS_HZ = 240
SUBSTEPS = PHYSICS_HZ // CONTROL_HZ
REWARD_AT_TARGET = 0.01
"""Ha et al.'s reward: per arm and step at its target; +REWARD_ALL_AT_TARGET to every arm when
all are there; REWARD_CONTACT to an arm in a contact (the QL critics' returns use the same)."""
REWARD_ALL_AT_TARGET = 1.0
REWARD_CONTACT = -0.05
MOVING_SECONDS = 10.0
"""Seconds over which a moving target goes from its start to its end configuration: Ha et al.'s
dynamic episode limit (``RealTimeEnv.episode_time_limit``), the timer of ``set_timer``."""


@dataclass(frozen=True)
class StepResult:
    """What one call of :meth:`World.step` did. Arrays are per arm."""

    executed: np.ndarray
    """``(N, 6)`` the joint deltas actually executed (after the clip; the demonstration label)."""
    collision: collision.Collision | None
    """The first contact during the step (its ``step`` is the sub-step index), or None."""
    at_target: np.ndarray
    """``(N,)`` bool after the step."""
    success: bool
    """All arms at their targets after the step (and no collision)."""
    reward: np.ndarray
    """``(N,)`` Ha et al.'s reward summed over the sub-steps: -0.05 per colliding sub-step for
    the arms involved, +0.01 per sub-step at target, +1 to every arm when all are there."""
    done: bool
    """Collision, success or the step limit."""


@dataclass(frozen=True)
class Rollout:
    """What :meth:`World.rollout` did: T executed steps (it stops at the first collision, the
    first success or the step limit)."""

    states: np.ndarray
    """``(T + 1, N, 6)`` from the state before the first action to the last one reached."""
    executed: np.ndarray
    """``(T, N, 6)`` the deltas actually executed."""
    reward: np.ndarray
    """``(T, N)`` Ha et al.'s reward per step (one physics step per action in this mode)."""
    collision: collision.Collision | None
    """The first contact (its ``step`` indexes ``executed``), or None."""
    success: bool


class World:
    """A task's arms in a PyBullet scene of their own (an explicit DIRECT client).

    State: ``q`` ``(N, 6)`` radians; ``trajectory`` ``(steps + 1, N, 6)`` of every executed
    state, so that an episode can be re-checked afterwards.
    """

    def __init__(self, task: Task, config: WorldConfig = WorldConfig(), moving: bool = False):
        """``moving``: the task's target moves (Ha et al.'s dynamic benchmark): at control step k
        each arm's goal configuration is ``moving_from + min(k / 20 Hz / 10 s, 1) (moving_to -
        moving_from)`` and its target the forward kinematics of that; every step and rollout is
        judged against the targets of the step it reaches, and :attr:`targets` /
        :attr:`goal_config` (what observations, costs and experts read) are the current step's,
        unless a caller shows another step's (:meth:`show_targets`)."""
        self.task, self.config = task, config
        self.base_poses = task.base_poses
        self.targets = task.target_eff_poses
        self.goal_config = task.goal_config if task.goal_config is not None else goal_from_ik(task)
        if moving and not task.moving:
            from dgmap.errors import TaskError

            raise TaskError("has no moving target (start_goal_config and goal_config for every "
                            "arm); make moving-target tasks with `dgmap tasks --dynamic`",
                            path=task.id, field="start_goal_config")
        self.moving = moving
        self._scene: sim.BulletScene | None = None
        self.reset()

    @property
    def scene(self) -> sim.BulletScene:
        """The PyBullet scene, made on first use (the kinematic mode needs none to step), and
        kept in step with ``q``."""
        if self._scene is None:
            dyn = self.config.dynamics == "position_control"
            self._scene = sim.BulletScene(self.base_poses, gravity=dyn)
            if dyn:
                pb.setTimeStep(1.0 / PHYSICS_HZ, physicsClientId=self._scene.client)
            self._scene.set_configs(self.q)
        return self._scene

    @property
    def n_arms(self) -> int:
        return len(self.base_poses)

    def reset(self, q: np.ndarray | None = None) -> None:
        """Back to the task's start (or to ``q`` ``(N, 6)``), with an empty history."""
        self.q = np.array(self.task.start_config if q is None else q, dtype=np.float64)
        if self._scene is not None:
            self._scene.set_configs(self.q)
        self.steps = 0
        self._history = [self.q.copy()]
        self.last: StepResult | None = None
        self.show_targets(0)
        # contacts of the task's own start (foreign files only: the kit's generator refuses
        # them): allowed while they do not deepen, until clear (see standing_contacts)
        self.standing = (collision.state_contacts(self.segments(), self.config.margin)
                         if q is None else {})

    def set_history(self, states: np.ndarray) -> None:
        """Put the world at ``states[-1]`` with ``states`` ``(K, N, 6)`` as its observation
        history (to replay a recorded replanning call)."""
        states = np.asarray(states, dtype=np.float64)
        self.reset(states[-1])
        self._history = [s.copy() for s in states[-observation.N_FRAMES:]]

    @property
    def trajectory(self) -> np.ndarray:
        """``(T + 1, N, 6)``: every state of the episode so far, the start first."""
        return np.array(self._history)

    def recent_states(self, k: int = observation.N_FRAMES) -> np.ndarray:
        """``(<= k, N, 6)``: the last ``k`` states, oldest first: what the observation's frames
        are made of (and what :meth:`set_history` takes back)."""
        return np.array(self._history[-k:])

    # ----------------------------------------------------------------------------------------
    # Moving targets

    def moving_goals(self, steps) -> np.ndarray:
        """``(len(steps), N, 6)`` the goal configurations at control steps ``steps`` (the task's
        goal at every step when the target does not move)."""
        steps = np.atleast_1d(np.asarray(steps, dtype=np.float64))
        if not self.moving:
            return np.broadcast_to(self.goal_config, (len(steps), *self.goal_config.shape))
        a, b = self.task.moving_from, self.task.moving_to
        s = np.clip(steps / CONTROL_HZ / MOVING_SECONDS, 0.0, 1.0)[:, None, None]
        return a + s * (b - a)

    def moving_targets(self, steps) -> np.ndarray:
        """``(len(steps), N, 7)`` the targets at control steps ``steps``."""
        if not self.moving:
            return np.broadcast_to(self.targets, (len(np.atleast_1d(steps)), *self.targets.shape))
        return kinematics.ee_pose(self.moving_goals(steps), self.base_poses)

    def show_targets(self, step: int) -> None:
        """Set :attr:`targets` and :attr:`goal_config` (what planners read) to those of control
        step ``step`` (a moving target only; the loop shows a call the targets of the moment it
        started). Stepping shows the current step's again. :attr:`shown_step` says which step's
        they are (a sensor's time stamp)."""
        self.shown_step = step
        if self.moving:
            self.goal_config = self.moving_goals([step])[0]
            self.targets = kinematics.ee_pose(self.goal_config, self.base_poses)

    # ----------------------------------------------------------------------------------------
    # Criteria

    def segments(self, q: np.ndarray | None = None) -> np.ndarray:
        """Capsule end points ``(N, C, 2, 3)`` of state ``q`` (the current one if None)."""
        return collision.arm_segments(self.q if q is None else q, self.base_poses)

    def at_target(self, q: np.ndarray | None = None) -> np.ndarray:
        """``(N,)`` whether each arm's EE is within tolerance of its target."""
        return self.at_target_batch((self.q if q is None else q)[None])[0]

    def in_collision(self, q: np.ndarray | None = None) -> collision.Collision | None:
        """The contact of state ``q`` (N, 6) (the current one if None), or None."""
        return collision.first_collision(self.segments(q)[:, None], self.config.margin)

    def motion_collision(self, path: np.ndarray) -> collision.Collision | None:
        """The first contact on the way through states ``path`` ``(S + 1, N, 6)``, motions
        between them included (:func:`dgmap.world.collision.first_motion_collision`); its step is the
        index of the motion (path[k] -> path[k + 1])."""
        return collision.first_motion_collision(np.swapaxes(path, 0, 1), self.base_poses,
                                                self.config.margin)

    def standing_hits(self, path: np.ndarray, standing: dict):
        """:meth:`motion_collision` of ``path`` ``(S + 1, N, 6)`` with contacts ``standing``
        (:attr:`standing`'s form) allowed while they do not deepen: every other contact by the
        usual continuous rule, and each standing one's surface distance, at 8 points along every
        motion, never below where it stood at the start; a standing contact clear (at the
        world's margin) at a motion's end is released to the usual rules. Returns (the first
        contact or None, the standing contacts after each motion before it)."""
        n, margin, after = self.n_arms, self.config.margin, []
        for k in range(len(path) - 1):
            q0, q1 = path[k], path[k + 1]
            for i in range(n):
                for kind, j in (("ground", -1), ("self", i)):
                    if (kind, i, j) not in standing and collision.kind_motion_hit(
                            kind, path[k:k + 2, i], self.base_poses[i], margin=margin):
                        return collision.Collision(k, i, j, kind), after
            for i in range(n):
                for j in range(i + 1, n):
                    if ("arm", i, j) not in standing and collision.kind_motion_hit(
                            "arm", path[k:k + 2, i], self.base_poses[i], path[k:k + 2, j],
                            self.base_poses[j], margin):
                        return collision.Collision(k, i, j, "arm"), after
            for s in np.arange(1, 9) / 8:
                now = collision.contact_distance(self.segments(q0 + s * (q1 - q0)), standing)
                for key, d in now.items():
                    if d < standing[key] - 1e-9:  # deeper than it stood at the start
                        return collision.Collision(k, key[1], key[2], key[0]), after
            standing = {key: d0 for key, d0 in standing.items() if now[key] < margin}
            after.append(standing)
        return None, after

    # ----------------------------------------------------------------------------------------
    # Stepping

    def clip(self, delta_q: np.ndarray) -> np.ndarray:
        """Actions ``(N, 6)`` clipped to the per-step bound."""
        step = self.config.max_joint_step
        return np.clip(np.asarray(delta_q, dtype=np.float64), -step, step)

    def step(self, delta_q: np.ndarray) -> StepResult:
        """Execute one 20 Hz action ``(N, 6)`` (radians) for every arm."""
        delta_q = np.asarray(delta_q, dtype=np.float64)
        if delta_q.shape != (self.n_arms, ur5.N_JOINTS):
            raise ValueError(f"action must have shape ({self.n_arms}, 6), got {delta_q.shape}")
        if not np.all(np.isfinite(delta_q)):
            raise ValueError("action contains NaN or infinity")
        start = self.q.copy()
        target = np.clip(start + self.clip(delta_q), -ur5.JOINT_LIMITS, ur5.JOINT_LIMITS)
        if self.config.dynamics == "kinematic":
            states = target[None]
        else:
            states = self._simulate(target)
        self.q = states[-1].copy()
        if self.config.dynamics == "kinematic" and self._scene is not None:
            self._scene.set_configs(self.q)
        self.steps += 1
        self._history.append(self.q.copy())
        self.show_targets(self.steps)  # judged against the targets of the step it reaches

        reward = np.zeros(self.n_arms)
        first_hit, at = None, None
        path = np.concatenate([start[None], states])
        for k, q in enumerate(states):
            if self.standing:
                hit, after = self.standing_hits(path[k:k + 2], self.standing)
                self.standing = after[-1] if after else self.standing
            else:
                hit = self.motion_collision(path[k:k + 2])  # the state and the way there
            at = self.at_target(q)
            reward += REWARD_AT_TARGET * at + (REWARD_ALL_AT_TARGET if at.all() else 0.0)
            if hit is not None:
                reward[hit.i] += REWARD_CONTACT
                if hit.j >= 0 and hit.j != hit.i:
                    reward[hit.j] += REWARD_CONTACT
                if first_hit is None:
                    first_hit = hit._replace(step=k)
        success = bool(at.all()) and first_hit is None
        done = first_hit is not None or success or self.steps >= self.config.max_steps
        self.last = StepResult(self.q - start, first_hit, at, success, reward, done)
        return self.last

    def rollout(self, actions: np.ndarray) -> "Rollout":
        """Execute a whole action sequence ``(T, N, 6)`` at once (kinematic mode only), with the
        same result as calling :meth:`step` T times and stopping at ``done``; used to replay
        demonstrations fast. The world is left at the last executed state."""
        if self.config.dynamics != "kinematic":
            raise ValueError("rollout() replays kinematic dynamics only; use step() for "
                             "position_control")
        actions = np.asarray(actions, dtype=np.float64)
        if actions.ndim != 3 or actions.shape[1:] != (self.n_arms, ur5.N_JOINTS):
            raise ValueError(f"actions must have shape (T, {self.n_arms}, 6), got {actions.shape}")
        clipped = self.clip(actions)
        states = np.empty((len(actions) + 1, self.n_arms, ur5.N_JOINTS))
        states[0] = self.q
        for t in range(len(actions)):  # sequential: the joint limits clip each step
            states[t + 1] = np.clip(states[t] + clipped[t], -ur5.JOINT_LIMITS, ur5.JOINT_LIMITS)
        if self.standing:
            hit, after = self.standing_hits(states, self.standing)
        else:
            hit = self.motion_collision(states)  # step t: the motion states[t] -> states[t + 1]
        at = self.at_target_batch(states[1:], self.moving_targets(self.steps + 1 + np.arange(len(actions)))
                                  if self.moving else None)          # (T, N)
        all_at = at.all(-1)
        first_hit = hit.step if hit is not None else np.inf
        first_success = int(np.argmax(all_at)) if all_at.any() else np.inf
        limit = self.config.max_steps - self.steps
        if limit < 1:
            raise ValueError(f"the episode is over: {self.steps} of {self.config.max_steps} steps done")
        n = int(min(len(actions), limit, first_hit + 1, first_success + 1))
        collided = first_hit < n
        reward = REWARD_AT_TARGET * at[:n] + all_at[:n, None] * REWARD_ALL_AT_TARGET
        if collided:
            reward[hit.step, hit.i] += REWARD_CONTACT
            if hit.j >= 0 and hit.j != hit.i:
                reward[hit.step, hit.j] += REWARD_CONTACT
        if self.standing and n:
            self.standing = after[n - 1] if n <= len(after) else self.standing
        for q in states[1:n + 1]:
            self._history.append(q.copy())
        self.q = states[n].copy()
        self.steps += n
        self.show_targets(self.steps)
        if self._scene is not None:
            self._scene.set_configs(self.q)
        success = first_success < n and not collided
        return Rollout(states[:n + 1], states[1:n + 1] - states[:n], reward,
                       hit if collided else None, success)

    def at_target_batch(self, states: np.ndarray, targets: np.ndarray | None = None) -> np.ndarray:
        """``(T, N)`` at-target flags of states ``(T, N, 6)`` against :attr:`targets` (or
        ``targets``, ``(N, 7)`` or one per state ``(T, N, 7)``)."""
        targets = self.targets if targets is None else targets
        ee = kinematics.ee_pose(states, self.base_poses)
        pos = np.linalg.norm(ee[..., :3] - targets[..., :3], axis=-1)
        rot = kinematics.rotation_distance(ee[..., 3:], targets[..., 3:])
        return (pos <= self.config.pos_tolerance) & (rot <= self.config.rot_tolerance)

    def _simulate(self, target: np.ndarray) -> np.ndarray:
        """Run the physics sub-steps towards ``target`` (N, 6); the joint states after each."""
        c = self.scene.client
        for arm, qa in zip(self.scene.arms, target):
            pb.setJointMotorControlArray(arm, list(range(ur5.N_JOINTS)), pb.POSITION_CONTROL,
                                         targetPositions=qa.tolist(),
                                         forces=list(ur5.EFFORT_LIMITS), physicsClientId=c)
        states = []
        for _ in range(SUBSTEPS):
            pb.stepSimulation(physicsClientId=c)
            states.append(self.scene.joint_positions())
        return np.array(states)

    # ----------------------------------------------------------------------------------------
    # Observations

    def _frames(self, arms, refs, layout: str) -> np.ndarray:
        """Arm ``arms[m]`` seen from the base of ``refs[m]``, in each of the last two recorded
        states: ``(2, M, W)``, oldest first (one batched observation for all of them)."""
        frames = np.stack(observation.padded_history(self._history))         # (2, N, 6)
        arms, refs = np.asarray(arms), np.asarray(refs)
        return observation.arm_observation(frames[:, arms], self.base_poses[arms],
                                           self.targets[arms], self.base_poses[refs],
                                           self.goal_config[arms], layout)

    def observe(self, layout: str = "paper") -> np.ndarray:
        """Every arm's 2-frame observation in its own base frame: ``(N, 2 W)``."""
        arms = np.arange(self.n_arms)
        return observation.stack_history(list(self._frames(arms, arms, layout)))

    def observe_pair(self, ego: int, other: int, layout: str = "paper") -> np.ndarray:
        """The dual-arm observation of ``ego`` against ``other`` ``(4 W,)``: per frame, the
        other arm seen from the ego's base, then the ego; oldest frame first."""
        return self.observe_pairs([(ego, other)], layout)[0]

    def observe_pairs(self, pairs, layout: str = "paper") -> np.ndarray:
        """:meth:`observe_pair` for every ``(ego, other)`` of ``pairs``: ``(P, 4 W)``."""
        pairs = np.asarray(pairs, dtype=int).reshape(-1, 2)
        if (pairs[:, 0] == pairs[:, 1]).any():
            raise ValueError("observe_pair needs two different arms")
        ego, other = pairs[:, 0], pairs[:, 1]
        f = self._frames(np.concatenate([other, ego]), np.concatenate([ego, ego]), layout)
        p = len(pairs)
        per_frame = [np.concatenate([fr[:p], fr[p:]], -1) for fr in f]        # (P, 2 W) each
        return observation.stack_history(per_frame)

    # ----------------------------------------------------------------------------------------

    def recheck(self, margin: float | None = None, model: str = "meshes") -> int | None:
        """Re-check the executed trajectory's states with PyBullet's own queries, on the real
        UR5's meshes (or ``model="capsules"``, the kit's own shapes): the first state in
        collision, or None."""
        with sim.PyBulletChecker(self.base_poses, model=model) as checker:
            return checker.first_collision_step(self.trajectory,
                                                self.config.margin if margin is None else margin)

    def close(self) -> None:
        if self._scene is not None:
            self._scene.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def goal_from_ik(task: Task) -> np.ndarray:
    """Goal configurations ``(N, 6)`` for a task given only by target poses: position-only IK
    seeded at home, as Ha et al.'s generator did (which keeps to its IK branch), then full-pose
    IK seeded there."""
    pos, quat = task.target_eff_poses[:, :3], task.target_eff_poses[:, 3:]
    q, _ = kinematics.solve_ik(pos, task.base_poses)
    q, ok = kinematics.solve_ik(pos, task.base_poses, q0=q, target_quat=quat, iters=500)
    if not ok.all():
        from dgmap.errors import TaskError

        raise TaskError(f"IK found no goal configuration for arms {np.nonzero(~ok)[0].tolist()}",
                        path=task.id, field="target_eff_poses")
    return q
