"""The world: the UR5 (``ur5``, ``ur5_mesh``), ``kinematics``, the capsule ``collision``
kernels, PyBullet scenes (``sim``), ``observation``\\ s, Ha et al.'s ``tasks`` and the multi-arm
world (``env``)."""
