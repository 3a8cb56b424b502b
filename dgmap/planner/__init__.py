"""The DG-MAP planner, in the paper's order: the segment ``cost``, FindFirstCollision
(``conflicts``), the ``search`` (Algorithm 1 with Rebranch and Repair) and the receding-horizon
``loop`` (the planners and ``run_episode``), whose names are re-exported here."""

from dgmap.planner.loop import (NO_SEARCH, REFERENCE, CallRecord, DGMAP, Episode, LastCall,
                                NoSearch, PlannerConfig, run_episode)
from dgmap.planner.protocol import Planner, check_planner

__all__ = ["NO_SEARCH", "REFERENCE", "CallRecord", "DGMAP", "Episode", "LastCall", "NoSearch", "Planner",
           "PlannerConfig", "check_planner", "run_episode"]
