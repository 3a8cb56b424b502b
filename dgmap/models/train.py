"""Training the diffusion models, and their checkpoints.

AdamW (lr 1e-4, weight decay 1e-6), cosine schedule with warm-up, an EMA of the weights (decay
0.999 after a warm-up, ``TrainConfig.ema_power``; the EMA weights are the ones saved and sampled
from), observation normalisers fitted on
the training split, a held-out validation split by demonstration. Runs on CUDA when present,
else on the CPU with all its cores.

Checkpoints are safetensors files; their metadata holds the model config, ``max_joint_step``
(the action normaliser: the world's per-step joint bound, radians), the dataset's manifest id and
sha256, the git revision and the kit's checkpoint version, and loading checks them and names what
does not match. A checkpoint written before the bound had one name in the kit (the shipped
``checkpoints/``) holds it as ``delta_max``, in its metadata and its weights, and loads the same.
The config's ``quat_convention`` is the observation quaternions' sign the model was trained with;
a checkpoint written before it existed (the shipped ``checkpoints/``) loads as
:data:`dgmap.world.observation.LEGACY_CONVENTION`, so it keeps seeing what it was trained on.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from dgmap.data import dataset as ds
from dgmap.world import observation
from dgmap.models.diffusion import DiffusionPolicy, ModelConfig
from dgmap.errors import DgmapError
from dgmap.io import checkout_relative
from dgmap.models.windows import Windows, split_streams

CHECKPOINT_VERSION = 1


class CheckpointError(DgmapError):
    pass


@dataclass(frozen=True)
class TrainConfig:
    """One training run."""

    model: ModelConfig = field(default_factory=ModelConfig)
    batch_size: int = 256
    steps: int = 5000
    """Optimiser steps; ignored when ``epochs`` is set."""
    epochs: float | None = None
    """Passes over the training windows (converted to steps once the data are loaded)."""
    lr: float = 1e-4
    weight_decay: float = 1e-6
    warmup_steps: int = 500
    ema_decay: float = 0.999
    ema_power: float | None = 0.75
    """The EMA's decay at update k is ``min(ema_decay, 1 - (1 + k) ** -ema_power)`` (Diffusion
    Policy's warm-up), so the average forgets the first, untrained weights; None: ``ema_decay``
    from the first update. With 0.999 from the start, a 2000-step run keeps 0.999^2000 = 13.5%
    of its first update's weights and about 22% from its first 500 steps (docs/models.md,
    "EMA weights")."""
    val_fraction: float = 0.05
    val_every: int = 250
    seed: int = 0
    focus: float = 1.0
    """Sampling weight of the windows that start within ``focus_span`` steps after a lead-in
    (1: uniform). The dual-arm model's give-way episodes hand over to the expert there, and that
    moment is what Repair calls it on: its profiles draw the first 2 windows 1000x (docs/models.md,
    "Training: the dual-arm model learns the hand-over")."""
    focus_span: int = 16

    def to_dict(self) -> dict:
        d = asdict(self)
        d["model"] = self.model.to_dict()
        return d


def ema_of(policy: torch.nn.Module, decay: float, power: float | None = None):
    """An exponential moving average of ``policy``'s weights (and buffers), updated by its
    ``update_parameters(policy)``: decay ``decay``, or with ``power`` the warm-up
    ``min(decay, 1 - (1 + k) ** -power)`` at the k-th update (k = 0 copies the weights)."""
    from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

    if power is None:
        return AveragedModel(policy, multi_avg_fn=get_ema_multi_avg_fn(decay), use_buffers=True)

    def update(averaged: list, current: list, num_averaged) -> None:
        # once per update (and device group), in place: one host read of the count, not one
        # per parameter
        d = min(decay, 1.0 - (1.0 + float(num_averaged)) ** -power)
        for a, c in zip(averaged, current):
            a.mul_(d).add_(c, alpha=1.0 - d)

    return AveragedModel(policy, multi_avg_fn=update, use_buffers=True)


def update(loss: torch.Tensor, opt, sched, ema, policy: torch.nn.Module) -> float:
    """One optimiser step on ``loss``, then the learning-rate schedule's and the weights'
    average's (``ema`` of ``policy``); the loss's value."""
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    sched.step()
    ema.update_parameters(policy)
    return loss.item()


class WindowDraws:
    """The training batches' window indices: uniform, or with ``config.focus`` on the windows
    just after a lead-in (:meth:`Windows.weights`), from ``config.seed``'s generator. ``config``:
    a :class:`TrainConfig`, or anything with its ``batch_size``, ``seed``, ``focus`` and
    ``focus_span`` (the QL fine-tune's :class:`dgmap.models.ql.QLConfig`)."""

    def __init__(self, windows: Windows, config: TrainConfig):
        self.n, self.batch_size = len(windows), config.batch_size
        self.rng = np.random.default_rng(config.seed)
        self.cum, self.focused_share = None, None
        if config.focus != 1.0:
            w = windows.weights(config.focus, config.focus_span)
            self.cum = np.cumsum(w)
            self.focused_share = float(w[w != 1.0].sum() / self.cum[-1])  # of the windows drawn

    def next(self) -> np.ndarray:
        if self.cum is None:
            return self.rng.integers(0, self.n, self.batch_size)
        u = self.rng.uniform(0, self.cum[-1], self.batch_size)
        return np.minimum(np.searchsorted(self.cum, u, "right"), self.n - 1)


def new_policy(config: TrainConfig, windows: Windows, max_joint_step: float, dev=None) -> DiffusionPolicy:
    """An untrained policy of ``config.model`` with its observation normaliser fitted on (up to
    200,000 of) the training windows."""
    policy = DiffusionPolicy(config.model, max_joint_step).to(dev or "cpu")
    pick = np.random.default_rng(config.seed).choice(len(windows), min(len(windows), 200_000), replace=False)
    policy.fit_normaliser(torch.from_numpy(window_observations(windows, pick)).to(dev or "cpu"))
    return policy


def steps_for_epochs(epochs: float, windows: int, batch_size: int) -> int:
    return max(1, int(math.ceil(epochs * windows / batch_size)))


def window_observations(windows: Windows, idx: np.ndarray) -> np.ndarray:
    """Windows' observations in the kit's quaternion convention: a dataset collected before it
    holds w >= 0 quaternions (the model then re-signs them to its own, see DiffusionPolicy)."""
    return observation.to_convention(windows.obs(idx), windows.config.layout)


def device() -> torch.device:
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def _git_revision() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, cwd=Path(__file__).parent, timeout=5).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def train(data_path: str | Path, out: str | Path, config: TrainConfig,
          max_joint_step: float | None = None, progress: bool = True,
          epochs: float | None = None) -> dict:
    """Train one model on the dataset at ``data_path``; writes ``out`` (a .safetensors file)
    and ``out``.history.json; returns the history (losses per step, validation losses).
    ``max_joint_step``: the action normaliser (radians; default: the dataset's world's)."""
    from diffusers.optimization import get_cosine_schedule_with_warmup

    torch.manual_seed(config.seed)
    data = ds.load_dataset(data_path, require=("obs", "action", "expert"))
    if max_joint_step is None:
        max_joint_step = float(data.attrs["settings"]["world"]["max_joint_step"])
    train_streams, val_streams = split_streams(data, config.val_fraction, config.seed)
    windows = Windows(data, config.model, train_streams)
    val = Windows(data, config.model, val_streams) if len(val_streams) else None
    epochs = config.epochs if epochs is None else epochs
    if epochs is not None:
        config = replace(config, epochs=epochs,
                         steps=steps_for_epochs(epochs, len(windows), config.batch_size))
    dev = device()
    policy = new_policy(config, windows, max_joint_step, dev)
    ema = ema_of(policy, config.ema_decay, config.ema_power)
    # fused: one kernel for the whole update (26 -> 7 ms per step at the cpu profile, 2 cores;
    # python bench/training.py)
    opt = torch.optim.AdamW(policy.net.parameters(), lr=config.lr, weight_decay=config.weight_decay,
                            fused=True)
    sched = get_cosine_schedule_with_warmup(opt, config.warmup_steps, config.steps)
    draws = WindowDraws(windows, config)
    history = {"loss": [], "val": [], "config": config.to_dict(), "windows": len(windows)}
    if draws.focused_share is not None:
        history["focused_share"] = draws.focused_share
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=config.steps, desc=f"train {config.model.model}", unit="step")
    t0 = time.perf_counter()
    for step in range(config.steps):
        idx = draws.next()
        obs = torch.from_numpy(window_observations(windows, idx)).to(dev)
        act = torch.from_numpy(windows.actions(idx)).to(dev)
        history["loss"].append(update(policy.compute_loss(obs, act), opt, sched, ema, policy))
        if val is not None and ((step + 1) % config.val_every == 0 or step + 1 == config.steps):
            history["val"].append((step + 1, validation_loss(ema.module, val, seed=config.seed)))
        if bar is not None:
            bar.update(1)
            if step % 20 == 0:
                bar.set_postfix(loss=f"{np.mean(history['loss'][-50:]):.4f}")
    if bar is not None:
        bar.close()
    history["seconds"] = time.perf_counter() - t0
    save_checkpoint(out, ema.module, data_path=data_path, extra={"train": config.to_dict()})
    Path(f"{out}.history.json").write_text(json.dumps(history))
    return history


@torch.no_grad()
def validation_loss(policy: DiffusionPolicy, windows: Windows, n: int = 2048, seed: int = 0) -> float:
    """The diffusion loss on (up to) ``n`` validation windows, with fixed noise."""
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(windows), min(n, len(windows)), replace=False)
    dev = policy.max_joint_step.device
    g = torch.Generator(device=dev).manual_seed(seed)
    obs = torch.from_numpy(window_observations(windows, idx)).to(dev)
    act = torch.from_numpy(windows.actions(idx)).to(dev)
    return float(policy.compute_loss(obs, act, generator=g))


# --------------------------------------------------------------------------------------------
# Checkpoints


def save_checkpoint(path: str | Path, policy: DiffusionPolicy, data_path: str | Path | None = None,
                    half: bool = False, extra: dict | None = None) -> Path:
    """The policy's weights (fp16 if ``half``; normalisers stay fp32) and metadata, atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {}
    for k, v in policy.state_dict().items():
        v = v.detach().cpu().contiguous()
        state[k] = v.half() if half and k.startswith("net.") and v.is_floating_point() else v
    meta = {"dgmap_checkpoint": str(CHECKPOINT_VERSION), "config": json.dumps(policy.config.to_dict()),
            "max_joint_step": str(float(policy.max_joint_step)), "git_revision": _git_revision(),
            "dataset": "", "dataset_sha256": ""}
    if data_path is not None:
        meta["dataset"] = checkout_relative(data_path)
        try:
            from dgmap.manifest import artifact_sha256

            meta["dataset_sha256"] = artifact_sha256(data_path)[0]
        except DgmapError:
            pass
    if extra:
        meta["extra"] = json.dumps(extra)
    return write_safetensors(path, state, meta)


def write_safetensors(path: Path, state: dict, meta: dict) -> Path:
    """``state`` with its string metadata ``meta`` to ``path``, atomically (a temporary file
    beside it, then a rename): the models' checkpoints and the QL critics."""
    from safetensors.torch import save_file

    tmp = path.with_name(f".{path.name}.tmp")
    save_file(state, str(tmp), metadata=meta)
    os.replace(tmp, path)
    return path


def read_safetensors(path: str | Path, what: str = "checkpoint") -> tuple[dict, dict]:
    """(tensors, metadata) of the safetensors file at ``path``; a missing or unreadable file is
    a :class:`CheckpointError` that names it (``what``: the missing file's kind in the message)."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file, safe_open

    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"{path}: no such {what}")
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
        return load_file(str(path)), meta
    except (SafetensorError, OSError, ValueError) as e:
        raise CheckpointError(f"{path}: not a readable safetensors file ({e})") from None


def load_checkpoint(path: str | Path, model: str | None = None, layout: str | None = None,
                    map_location: str | torch.device = "cpu") -> DiffusionPolicy:
    """A policy from a checkpoint, in float32; ``model``/``layout``: what the caller needs."""
    path = Path(path)
    state, meta = read_safetensors(path)
    if meta.get("dgmap_checkpoint") != str(CHECKPOINT_VERSION):
        raise CheckpointError(f"{path}: checkpoint version {meta.get('dgmap_checkpoint')!r}, this "
                              f"kit reads version {CHECKPOINT_VERSION}")
    cfg = json.loads(meta["config"])
    cfg["down_dims"] = tuple(cfg["down_dims"])
    cfg.setdefault("quat_convention", observation.LEGACY_CONVENTION)  # written before it existed
    cfg.setdefault("world", observation.LEGACY_WORLD)  # written before the EE was Ha et al.'s
    try:
        config = ModelConfig(**cfg)
        observation.check_world(config.world, str(path))
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"{path}: bad model config in the metadata ({e})") from None
    if model is not None and config.model != model:
        raise CheckpointError(f"{path}: a {config.model!r} model, but a {model!r} model is needed")
    if layout is not None and config.layout != layout:
        raise CheckpointError(f"{path}: observation layout {config.layout!r}, but {layout!r} is needed")
    if "delta_max" in state:  # the bound's old name (the shipped checkpoints)
        state["max_joint_step"] = state.pop("delta_max")
    policy = DiffusionPolicy(config, float(meta.get("max_joint_step", meta.get("delta_max"))))
    try:
        policy.load_state_dict({k: v.float() for k, v in state.items()})
    except RuntimeError as e:
        raise CheckpointError(f"{path}: weights do not fit the config ({str(e)[:200]})") from None
    policy.metadata = meta
    return policy.to(map_location).eval()
