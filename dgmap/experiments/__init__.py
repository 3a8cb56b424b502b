"""The paper's experiments: ``profiles`` (smoke / cpu / paper), the Ha et al. ``baselines``, the
``benchmark`` runner, the models' ``evaluation``, ``tables`` and their ``stats``."""
