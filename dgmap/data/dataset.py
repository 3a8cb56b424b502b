"""Demonstration datasets: zarr v3 stores in the replay-buffer layout.

One layout for every kind (single-, dual- and multi-arm). An N-arm demonstration gives N
*streams*, one per ego arm; a stream is what the buffer calls an episode::

    data/obs                (S, 57)      the ego's observation (paper layout) before each action
    data/goal_delta         (S, 6)       q_goal - q of the ego (the goal-augmented extra)
    data/action             (S, 6)       the delta the world executed (radians)
    data/reward             (S,)         Ha et al.'s reward of the ego for that step
    data/terminal           (S,)         True on the stream's last step
    data/expert             (S,)         False on lead-in steps of recovery episodes (not labels)
    data/others_obs         (S, K, 57)   the other arms seen from the ego's base, arm order
    data/others_goal_delta  (S, K, 6)    (K = max arms - 1; absent for single-arm data;
                                          NaN rows where an episode has fewer arms)
    meta/episode_ends       (E,)         end index (exclusive) of each stream in data/*
    meta/source             (E,)         the collection slot (demonstration) a stream comes from
    meta/ego, meta/n_arms, meta/variant, meta/difficulty                 (E,)
    meta/base_poses, meta/start_config, meta/goal_config, meta/target_eff_poses   (E, N_max, .)

Steps are float32 (int for indices); S is the total step count over streams. Group attributes
hold the collection settings. A store is written to a temporary folder and renamed into place.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zarr

from dgmap.errors import DgmapError

VARIANTS = ("plain", "perturbed", "near_goal", "moving_away", "conflict", "yield", "give_way")
"""Episode variants: expert from the task's start, single-arm recovery episodes starting off the
path, or dual-arm episodes whose expert starts just before the arms' own plans collide: the
joint expert (conflict), one arm waiting for the other to pass (yield), or one arm (the only
labelled stream) planning around the other, which keeps to its own plan (give_way)."""
STEP_KEYS = ("obs", "goal_delta", "action", "reward", "terminal", "expert")
OTHER_KEYS = ("others_obs", "others_goal_delta")
META_KEYS = ("source", "ego", "n_arms", "variant", "difficulty", "base_poses", "start_config",
             "goal_config", "target_eff_poses")
CHUNK_ROWS = 65536


class DatasetError(DgmapError):
    """A dataset that is missing, empty, or not of the shape a consumer needs."""


@dataclass
class Dataset:
    """A loaded dataset: ``data[key]`` arrays over all steps, ``meta[key]`` per stream."""

    data: dict[str, np.ndarray]
    meta: dict[str, np.ndarray]
    attrs: dict

    @property
    def n_streams(self) -> int:
        return len(self.meta["episode_ends"])

    @property
    def n_steps(self) -> int:
        return int(self.meta["episode_ends"][-1]) if self.n_streams else 0

    def stream(self, e: int) -> dict[str, np.ndarray]:
        """The steps of stream ``e``: ``{key: (T, ...)}``."""
        ends = self.meta["episode_ends"]
        lo = 0 if e == 0 else int(ends[e - 1])
        return {k: v[lo:int(ends[e])] for k, v in self.data.items()}

    def demonstrations(self, limit: int | None = None, sources=None):
        """Yield ``(task, states)`` per demonstration (in slot order, or of the given
        ``sources``): the task as recorded (start = the demonstration's first state) and the
        executed joint states ``(T + 1, N, 6)``, rebuilt from the start and the actions."""
        from dgmap.world.tasks import Task

        if sources is None:
            sources = np.unique(self.meta["source"])[:limit]
        for source in sources:
            streams = np.nonzero(self.meta["source"] == source)[0]
            e = streams[0]
            n = int(self.meta["n_arms"][e])
            task = Task(f"demo-{int(source)}", self.meta["base_poses"][e, :n],
                        self.meta["start_config"][e, :n], self.meta["goal_config"][e, :n],
                        self.meta["target_eff_poses"][e, :n], float(self.meta["difficulty"][e]))
            actions = np.stack([self.stream(k)["action"] for k in streams], 1).astype(np.float64)
            states = np.concatenate([task.start_config[None],
                                     task.start_config + np.cumsum(actions, 0)])
            yield task, states

    def stream_slices(self) -> list[slice]:
        ends = self.meta["episode_ends"]
        starts = np.concatenate([[0], ends[:-1]])
        return [slice(int(a), int(b)) for a, b in zip(starts, ends)]


def write_dataset(path: str | Path, data: dict[str, np.ndarray], meta: dict[str, np.ndarray],
                  attrs: dict) -> Path:
    """Write a store at ``path`` atomically (a temporary sibling, then a rename)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    root = zarr.open_group(str(tmp), mode="w", zarr_format=3)
    root.attrs.update(attrs)
    for group, arrays in (("data", data), ("meta", meta)):
        for key, value in arrays.items():
            value = np.ascontiguousarray(value)
            chunks = (min(CHUNK_ROWS, max(1, len(value))),) + value.shape[1:]
            arr = root.create_array(f"{group}/{key}", shape=value.shape, dtype=value.dtype,
                                    chunks=chunks)
            if value.size:
                arr[...] = value
    if path.exists():
        old = path.with_name(f".{path.name}.old")
        os.replace(path, old)
        os.replace(tmp, path)
        shutil.rmtree(old)
    else:
        os.replace(tmp, path)
    return path


def load_dataset(path: str | Path, require: tuple[str, ...] = ()) -> Dataset:
    """Read a whole store into memory. ``require``: data keys the caller needs."""
    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path}: no dataset here")
    try:
        root = zarr.open_group(str(path), mode="r")
        data = {k: root[f"data/{k}"][...] for k in root["data"].array_keys()}
        meta = {k: root[f"meta/{k}"][...] for k in root["meta"].array_keys()}
    except (KeyError, FileNotFoundError, ValueError) as e:
        raise DatasetError(f"{path}: not a dgmap dataset ({e})") from None
    if "episode_ends" not in meta or not len(meta["episode_ends"]):
        raise DatasetError(f"{path}: the dataset is empty (no episodes)")
    missing = [k for k in require if k not in data]
    if missing:
        raise DatasetError(f"{path}: missing data keys {missing} (has {sorted(data)})")
    return Dataset(data, meta, dict(root.attrs))
