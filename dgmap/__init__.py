"""dgmap: a reproducibility kit for Diffusion-Guided Multi-Arm Motion Planning (DG-MAP).

The package is laid out like the method, each folder a layer that imports only the ones above
it in this list (``tests/test_layout.py`` holds it to that):

* ``world``: the UR5 and its real meshes, kinematics, the collision kernels, PyBullet scenes,
  observations, Ha et al.'s tasks, the multi-arm world.
* ``data``: the expert (BiRRT), demonstrations and their collection, the dataset layout.
* ``models``: training windows, the conditional UNet, the diffusion policy, training.
* ``planner``: the cost, FindFirstCollision, the search with Rebranch and Repair, the
  receding-horizon DG-MAP loop and episodes.
* ``experiments``: profiles, baselines, the benchmark, ablations, evaluation, tables.
* ``viz``: matplotlib figures and Rerun recordings.

Beside them: ``errors``, ``io``, ``manifest`` and ``runner`` (the process/Ray runner) used by
every layer, and ``cli`` and ``api`` (:func:`plan`, DG-MAP on one's own arms) on top.
"""



def __getattr__(name):
    """``dgmap.plan`` and ``dgmap.PlanResult`` (:mod:`dgmap.api`), imported on first use so
    that ``import dgmap`` stays light."""
    if name in ("plan", "PlanResult"):
        from dgmap import api

        return getattr(api, name)
    raise AttributeError(f"module 'dgmap' has no attribute {name!r}")
