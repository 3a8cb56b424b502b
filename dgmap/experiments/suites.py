"""Task suites beyond the paper's benchmark.

**conflict** (``dgmap tasks --suite conflict``): Ha et al.'s generator and buckets, the same draws
as the test set (a kept task is the test task of the same id), keeping a task only when the arms'
own single-arm expert plans, executed side by side in time, collide: the test the dual-arm data
uses (:func:`dgmap.data.collect.independent_plans`). On the paper's benchmark only 3-10% of
DG-MAP's episodes meet a conflict in its search; this suite asks for coordination in each task.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dgmap.data import collect
from dgmap.errors import TaskError
from dgmap.world import tasks

SUITES = ("conflict",)


@dataclass
class SuiteDraw:
    """What a suite's draw kept: the tasks, how many were drawn, and why the others were not."""

    kept: list = field(default_factory=list)
    drawn: int = 0
    no_conflict: int = 0
    no_plan: int = 0

    @property
    def share(self) -> float:
        return len(self.kept) / self.drawn if self.drawn else 0.0


def conflict_tasks(n_arms: int, bucket: str, count: int, seed: int = 0, split: str = "test",
                   max_draws: int | None = None) -> SuiteDraw:
    """The first ``count`` tasks of the ``(n_arms, bucket)`` draws of ``seed`` and ``split`` whose
    independent plans collide (at most ``max_draws`` draws, default 50 x ``count``). Each task's
    expert is seeded from the task, so the suite does not depend on the order of the draws."""
    if n_arms < 2:
        raise TaskError(f"a conflict needs at least 2 arms, got {n_arms}", field="arms")
    max_draws = max_draws or 50 * count
    out = SuiteDraw()
    for k in range(max_draws):
        if len(out.kept) >= count:
            break
        rng = np.random.default_rng(tasks.task_seed(seed, split, n_arms, bucket, k))
        task = tasks.generate_task(n_arms, bucket, rng, tasks.task_id(seed, split, n_arms, bucket, k))
        out.drawn += 1
        plans = collect.independent_plans(task, np.random.default_rng([seed, n_arms, k, 1]))
        if plans is None:
            out.no_plan += 1
        elif plans[1] is None:
            out.no_conflict += 1
        else:
            out.kept.append(task)
    return out
