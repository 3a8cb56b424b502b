"""Training windows from a demonstration dataset: (observation frames, 16 actions) pairs.

For a window starting at step t of a stream (only at expert steps: lead-in steps of recovery
episodes are context, not labels)::

    frames   o(t-1), o(t)          o(t-1) = o(t) at the stream's first step (repetition)
    actions  a(t) .. a(t + 15)     past the stream's end: ZERO deltas (the arm stays at its goal;
                                   repeating the last delta would teach it to overshoot)

A frame is one arm's observation in the chosen layout ('paper' 57 or 'goal' 63 numbers), or, for
the dual-arm model, the pair [other seen from the ego | ego] (2 x 57 or 2 x 63), oldest frame
first: the same layout as :meth:`dgmap.world.env.World.observe_pair`.
"""

from __future__ import annotations

import numpy as np

from dgmap.data.dataset import Dataset, DatasetError
from dgmap.models.diffusion import ModelConfig


def frames(data: Dataset, config: ModelConfig) -> np.ndarray:
    """Per-step frames ``(S, frame_width)`` float32 for the model's layout."""
    own = [data.data["obs"]]
    if config.layout == "goal":
        own.append(data.data["goal_delta"])
    own = np.concatenate(own, -1)
    if config.model == "single":
        return own.astype(np.float32)
    if "others_obs" not in data.data:
        raise DatasetError("the dual-arm model needs a dataset with the other arm's observation "
                           "(collect --kind dual); this one has none")
    other = [data.data["others_obs"][:, 0]]
    if config.layout == "goal":
        other.append(data.data["others_goal_delta"][:, 0])
    other = np.concatenate(other, -1)
    if np.isnan(other).any():
        raise DatasetError("some steps have no other arm (NaN rows): use a dual-arm dataset")
    return np.concatenate([other, own], -1).astype(np.float32)


class Windows:
    """Index of every training window of a dataset, and batch assembly.

    ``obs(idx)`` -> ``(B, T_o * frame_width)``; ``actions(idx)`` -> ``(B, T_p, 6)``.
    """

    def __init__(self, data: Dataset, config: ModelConfig, streams: np.ndarray | None = None):
        self.config = config
        self.frames = frames(data, config)
        if self.frames.shape[1] != config.frame_width:
            raise DatasetError(f"frames of width {self.frames.shape[1]} for a model expecting "
                               f"{config.frame_width}")
        self.action = data.data["action"].astype(np.float32)
        expert = data.data["expert"]
        ends = data.meta["episode_ends"]
        starts = np.concatenate([[0], ends[:-1]])
        chosen = np.arange(len(ends)) if streams is None else np.asarray(streams)
        if len(chosen) == 0:
            raise DatasetError("no streams to make windows from")
        t, first, last, lead = [], [], [], []
        for e in chosen:
            steps = np.arange(starts[e], ends[e])
            steps = steps[expert[steps]]
            t.append(steps)
            first.append(np.full(len(steps), starts[e]))
            last.append(np.full(len(steps), ends[e]))
            # the steps since the lead-in's end (-1: a stream without a lead-in)
            after = steps - steps[0] if len(steps) and steps[0] > starts[e] else np.full(len(steps), -1)
            lead.append(after)
        self.t, self.first, self.end, self.after_lead = (np.concatenate(x) for x in (t, first, last, lead))

    def weights(self, focus: float, span: int) -> np.ndarray:
        """Sampling weights of the windows: ``focus`` for those starting within ``span`` steps
        after a lead-in (the first steps of the expert where a recovery or conflict episode hands
        over), 1 for the others."""
        near = (self.after_lead >= 0) & (self.after_lead < span)
        return np.where(near, float(focus), 1.0)

    def __len__(self) -> int:
        return len(self.t)

    def obs(self, idx: np.ndarray) -> np.ndarray:
        t, first = self.t[idx], self.first[idx]
        hist = [np.maximum(t - k, first) for k in range(self.config.obs_frames - 1, -1, -1)]
        return np.concatenate([self.frames[h] for h in hist], -1)

    def actions(self, idx: np.ndarray) -> np.ndarray:
        steps = self.t[idx, None] + np.arange(self.config.horizon)
        inside = steps < self.end[idx, None]
        out = self.action[np.minimum(steps, self.end[idx, None] - 1)]
        return np.where(inside[..., None], out, 0.0).astype(np.float32)


def split_streams(data: Dataset, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Train and validation stream indices, split by demonstration (both arms of a dual
    demonstration land on the same side)."""
    sources = np.unique(data.meta["source"])
    rng = np.random.default_rng(seed)
    n_val = max(1, int(round(val_fraction * len(sources)))) if len(sources) > 1 else 0
    val_sources = rng.choice(sources, n_val, replace=False) if n_val else np.array([], int)
    is_val = np.isin(data.meta["source"], val_sources)
    return np.nonzero(~is_val)[0], np.nonzero(is_val)[0]
