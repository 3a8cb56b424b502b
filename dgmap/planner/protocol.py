"""What a planner is, for the kit's world, benchmark and tables: the one reference.

Every planner of the kit (DG-MAP and its variants, no search, the DAgger baselines, centralized
BiRRT) and any planner of one's own (``dgmap benchmark --planner path/to/file.py:MyPlanner``, or
``module.path:MyPlanner``; ``examples/prioritized.py``) is driven the same way by
:func:`dgmap.planner.run_episode`:

1. ``reset(seed)`` once before each episode, ``seed`` derived from the task's id: every random
   draw of the episode must come from it, so an episode's result does not depend on what ran
   before, on the worker or on the worker count.
2. ``plan(world)`` at the episode's start and again whenever the steps it returned have run:
   it returns ``(actions, steps, record)``:

   * ``actions``: ``(N, T, 6)`` joint deltas (radians per 20 Hz step), one row per arm; the world
     clips each to +-``world.config.max_joint_step`` and to the joint limits.
   * ``steps``: how many of the T to execute before the next call (at least 1; the loop executes
     ``min(steps, T)``, stopping earlier at a collision, at success or at the step limit).
   * ``record``: a :class:`~dgmap.planner.CallRecord` (or None). The benchmark's records and
     tables read ``seconds`` (the call's wall time) and, where present, ``expanded``,
     ``repairs``, ``root_conflict``, ``sample_seconds``, ``repair_seconds``, ``check_seconds``,
     ``search_seconds``, ``observe_seconds``, ``escape_seconds``, ``checks``, ``cache_hits``,
     ``escapes``, ``pair_escapes`` and ``collision_free`` (absent ones count as 0 / False).
     ``expanded`` also counts against a run's node budget.

What a planner reads: the :class:`~dgmap.world.env.World`'s public API only: ``n_arms``,
``base_poses``, ``q`` (the current state), ``targets`` (each arm's target ee_link pose),
``goal_config`` (the goal configuration the world judges reaching by: the task's own, or IK's
when it has none), ``steps``, ``config``, ``recent_states()``, ``observe()``/``observe_pairs()``
(the models' observations), ``at_target()``, ``segments()``, ``in_collision()`` and
``motion_collision()`` (the kit's checks, to test a plan before returning it). What it must not
do: step the world, ``reset`` it or set its history (the loop does), write to any attribute of
it, or read ``world.task`` (the task file's other fields, such as a file's ``start_goal_config``,
are not the planner's to see). The world judges every executed step the same way whatever the
planner: a planner cannot make a colliding step count as free.

:func:`check_planner` is what the kit asks of a class given by import path before it runs it.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Planner(Protocol):
    """A planner the kit can run: see the module's documentation."""

    def reset(self, seed: int) -> None:
        """Reseed before an episode."""

    def plan(self, world) -> tuple[np.ndarray, int, object]:
        """(actions ``(N, T, 6)``, steps to execute, record or None) from the world's state."""


REQUIRED = ("reset", "plan")


def check_planner(obj, name: str) -> None:
    """Raise ``TypeError`` naming what ``obj`` (made from ``name``) lacks of :class:`Planner`."""
    missing = [m for m in REQUIRED if not callable(getattr(obj, m, None))]
    if missing:
        raise TypeError(f"{name} is not a planner: it has no {' and no '.join(f'{m}()' for m in missing)} "
                        "(dgmap.planner.protocol.Planner: reset(seed) and plan(world) -> "
                        "(actions, steps, record))")
