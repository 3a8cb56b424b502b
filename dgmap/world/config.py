"""The world's settings (:class:`WorldConfig`), apart from the world itself so that the task
files (:mod:`dgmap.world.tasks`, which judge a goal by the world's tolerances) and the world
(:mod:`dgmap.world.env`, which runs a task) both import it and not each other."""

from __future__ import annotations

from dataclasses import dataclass

DYNAMICS = ("kinematic", "position_control")


@dataclass(frozen=True)
class WorldConfig:
    """Settings of the world; the defaults are the benchmark's."""

    dynamics: str = "kinematic"
    """'kinematic' (joints move by the clipped delta) or 'position_control' (PyBullet motors)."""
    max_joint_step: float = 0.02
    """Radians per 20 Hz step and joint: the clip bound of every action (and its normaliser)."""
    pos_tolerance: float = 0.03
    """Metres between EE and target for an arm to count as at its target."""
    rot_tolerance: float = 0.1
    """Radians between EE and target orientation (2 arccos |<q_a, q_b>|)."""
    max_steps: int = 400
    margin: float = 0.0
    """Metres: surfaces closer than this count as a collision."""

    def __post_init__(self):
        if self.dynamics not in DYNAMICS:
            raise ValueError(f"unknown dynamics {self.dynamics!r}: expected one of {DYNAMICS}")
        for name in ("max_joint_step", "pos_tolerance", "rot_tolerance"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be at least 1, got {self.max_steps}")
