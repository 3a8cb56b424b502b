"""The conditional diffusion policy: normalisers, DDPM training loss, DDPM and DDIM sampling.

Horizons (docs/models.md; one replanning call at step t)::

    observations   |o(t-1)|o(t)|                       T_o = 2 frames (condition)
    actions               |a(t) a(t+1) ...  a(t+15)|   T_p = 16 predicted
    executed              |a(t) ... a(t + t* - 1)|     the planner executes t* <= T_p of them

Schedules come from diffusers (a well-kept implementation): DDPM with K = 100 steps and the
squared-cosine schedule (iDDPM), epsilon prediction, clipped samples; DDIM on the same trained
model with *trailing* timestep spacing (10 of 100 steps start at t = 99, not 90).

Normalisation: observations min-max to [-1, 1] per dimension, fitted on the training data
(dimensions that never change map to 0); actions divided by the world's per-step clip bound
``max_joint_step`` (radians; so every motion the world allows is representable,
docs/data.md).

Quaternion sign: a model sees its observations' quaternions in the convention it was trained
with (``ModelConfig.quat_convention``, see :mod:`dgmap.world.observation`). Observations come in the
kit's :data:`dgmap.world.observation.CONVENTION`; a model of another convention re-signs them first.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from dgmap.world import observation
from dgmap.models.engine import Denoiser, OpenVINONet
from dgmap.models.unet import ConditionalUnet1D

MODELS = ("single", "dual")
PREDICTIONS = ("epsilon", "sample")
"""What the network predicts: 'epsilon' (the noise, a diffusion model trained by
:meth:`DiffusionPolicy.compute_loss`) or 'sample' (the clean actions in one pass from pure noise:
a one-step student distilled from such a model, :mod:`dgmap.models.distil`)."""
SAMPLERS = ("ddpm", "ddim")
ENGINES = ("fast", "eager", "openvino")
"""How sampling evaluates the network: 'fast' (:class:`dgmap.models.engine.Denoiser`: FiLM
terms once per call, Mish by one exponential), 'eager' (the module as Diffusion Policy
writes it, every term at every step; the reference configuration's) or 'openvino'
(:class:`dgmap.models.engine.OpenVINONet`, OpenVINO's CPU plugin in fp32; optional package)."""


@dataclass(frozen=True)
class ModelConfig:
    """Shape of one diffusion model."""

    model: str = "single"
    """'single' (epsilon_theta1: own frames) or 'dual' (epsilon_theta2: paired frames)."""
    layout: str = "goal"
    """Observation layout per arm: 'paper' (57 numbers) or 'goal' (63: adds q_goal - q)."""
    down_dims: tuple[int, ...] = (256, 512, 1024)
    horizon: int = 16
    obs_frames: int = 2
    diffusion_steps: int = 100
    action_dim: int = 6
    quat_convention: str = observation.CONVENTION
    """Sign of the observation's quaternions the model was trained with (a checkpoint that
    records none: :data:`dgmap.world.observation.LEGACY_CONVENTION`)."""
    world: str = observation.WORLD
    """The world the model was trained in (a checkpoint that records none:
    :data:`dgmap.world.observation.LEGACY_WORLD`, which loads with a warning)."""
    prediction: str = "epsilon"
    """One of :data:`PREDICTIONS` (a checkpoint that records none: 'epsilon')."""

    def __post_init__(self):
        if self.model not in MODELS:
            raise ValueError(f"unknown model {self.model!r}: expected one of {MODELS}")
        observation.frame_width(self.layout)
        if self.quat_convention not in observation.QUAT_CONVENTIONS:
            raise ValueError(f"unknown quaternion convention {self.quat_convention!r}: expected "
                             f"one of {observation.QUAT_CONVENTIONS}")
        if self.horizon % 4:
            raise ValueError(f"horizon must be divisible by 4 (two downsamplings), got {self.horizon}")
        if len(self.down_dims) != 3:
            raise ValueError(f"down_dims needs three levels, got {self.down_dims}")
        if self.prediction not in PREDICTIONS:
            raise ValueError(f"unknown prediction {self.prediction!r}: expected one of {PREDICTIONS}")

    @property
    def arms(self) -> int:
        return 1 if self.model == "single" else 2

    @property
    def frame_width(self) -> int:
        """Numbers per observation frame: one arm's, or the pair's (other, then ego)."""
        return self.arms * observation.LAYOUTS[self.layout]

    @property
    def cond_dim(self) -> int:
        return self.obs_frames * self.frame_width

    def to_dict(self) -> dict:
        d = asdict(self)
        d["down_dims"] = list(d["down_dims"])
        return d


def make_schedulers(steps: int = 100):
    """(DDPM, DDIM) schedulers of diffusers with the kit's settings."""
    from diffusers import DDIMScheduler, DDPMScheduler

    common = dict(num_train_timesteps=steps, beta_schedule="squaredcos_cap_v2", clip_sample=True,
                  prediction_type="epsilon")
    return DDPMScheduler(**common), DDIMScheduler(**common, timestep_spacing="trailing",
                                                  set_alpha_to_one=True)


class DiffusionPolicy(nn.Module):
    """epsilon_theta with its normalisers. Tensors in and out are in world units.

    obs: ``(B, cond_dim)`` the flattened frames (oldest first); actions: ``(B, T_p, 6)`` radians.
    """

    def __init__(self, config: ModelConfig, max_joint_step: float,
                 obs_min: torch.Tensor | None = None, obs_max: torch.Tensor | None = None):
        super().__init__()
        self.config = config
        self.net = ConditionalUnet1D(config.action_dim, config.cond_dim, config.down_dims)
        self.register_buffer("max_joint_step", torch.tensor(float(max_joint_step)))
        self.register_buffer("obs_min", torch.zeros(config.cond_dim) if obs_min is None else obs_min.float())
        self.register_buffer("obs_max", torch.ones(config.cond_dim) if obs_max is None else obs_max.float())
        self.train_scheduler, self.ddim_scheduler = make_schedulers(config.diffusion_steps)

    # -- normalisation ---------------------------------------------------------------------

    def in_convention(self, obs: torch.Tensor) -> torch.Tensor:
        """Observations of the kit's convention re-signed to the model's (a no-op for a model
        trained with the kit's own)."""
        if self.config.quat_convention == observation.CONVENTION:
            return obs
        return observation.to_convention(obs, self.config.layout, self.config.quat_convention)

    def fit_normaliser(self, obs: torch.Tensor) -> None:
        """Min and max of every observation dimension of ``obs`` ``(N, cond_dim)``."""
        obs = self.in_convention(obs)
        self.obs_min.copy_(obs.min(0).values)
        self.obs_max.copy_(obs.max(0).values)

    def normalise_obs(self, obs: torch.Tensor) -> torch.Tensor:
        """``obs`` ``(B, cond_dim)`` in the kit's convention -> the network's condition."""
        obs = self.in_convention(obs)
        span = self.obs_max - self.obs_min
        safe = torch.where(span > 1e-6, span, torch.ones_like(span))
        out = 2 * (obs - self.obs_min) / safe - 1
        return torch.where(span > 1e-6, out, torch.zeros_like(out)).clamp(-1.5, 1.5)

    # -- training ----------------------------------------------------------------------------

    def compute_loss(self, obs: torch.Tensor, actions: torch.Tensor,
                     generator: torch.Generator | None = None) -> torch.Tensor:
        """Mean squared error of the predicted noise, one random step per sample."""
        if self.config.prediction != "epsilon":
            raise ValueError("compute_loss trains a noise predictor; a one-step student learns "
                             "from its teacher (dgmap.models.distil)")
        x0 = (actions / self.max_joint_step).clamp(-1, 1)
        noise = torch.randn(x0.shape, generator=generator, device=x0.device)
        k = torch.randint(0, self.config.diffusion_steps, (x0.shape[0],), generator=generator,
                          device=x0.device)
        xk = self.train_scheduler.add_noise(x0, noise, k)
        return nn.functional.mse_loss(self.net(xk, k, self.normalise_obs(obs)), noise)

    # -- sampling ----------------------------------------------------------------------------

    def openvino(self) -> OpenVINONet:
        """This policy's network under OpenVINO (converted on first use, kept with the policy;
        weights changed after that are not seen: call again after ``load_state_dict``)."""
        if getattr(self, "_openvino_net", None) is None:
            self._openvino_net = OpenVINONet(self.net, self.config.horizon, self.config.action_dim,
                                             self.config.cond_dim)
        return self._openvino_net

    @torch.no_grad()
    def sample(self, obs: torch.Tensor, sampler: str = "ddim", steps: int = 10,
               generator: torch.Generator | None = None, trace: list | None = None,
               engine: str = "fast", noise: torch.Tensor | None = None) -> torch.Tensor:
        """Actions ``(B, T_p, 6)`` for observations ``(B, cond_dim)``: every row is an
        independent sample (repeat a row B times for B candidates). ``steps`` is used by DDIM
        only; DDPM runs the full chain. ``trace``, if given, receives ``(k, x_k)`` in world units
        after every denoising step (to show the process). ``engine``: one of :data:`ENGINES`.
        A one-step student (``config.prediction == 'sample'``) makes its actions in one pass
        from the noise; ``sampler`` and ``steps`` do not apply to it. ``noise`` ``(B, T_p, 6)``:
        the chain's start (default: drawn from ``generator``; DDIM is then deterministic)."""
        if sampler not in SAMPLERS:
            raise ValueError(f"unknown sampler {sampler!r}: expected one of {SAMPLERS}")
        if engine not in ENGINES:
            raise ValueError(f"unknown engine {engine!r}: expected one of {ENGINES}")
        cond = self.normalise_obs(obs.to(self.obs_min.dtype))
        shape = (obs.shape[0], self.config.horizon, self.config.action_dim)
        x = (torch.randn(shape, generator=generator, device=obs.device, dtype=cond.dtype)
             if noise is None else noise.to(cond.dtype))
        if self.config.prediction == "sample":
            x = self.one_step(x, cond, engine)
            if trace is not None:
                trace.append((0, (x.clamp(-1, 1) * self.max_joint_step).clone()))
            return x.clamp(-1, 1) * self.max_joint_step
        if sampler == "ddpm":
            scheduler = self.train_scheduler
            scheduler.set_timesteps(self.config.diffusion_steps)
        else:
            scheduler = self.ddim_scheduler
            scheduler.set_timesteps(steps)
        denoiser = Denoiser(self.net, cond, scheduler.timesteps.to(obs.device)) if engine == "fast" else None
        compiled = self.openvino() if engine == "openvino" else None
        for s, k in enumerate(scheduler.timesteps):
            if denoiser is not None:
                eps = denoiser(x, s)
            elif compiled is not None:
                eps = compiled(x, k, cond)
            else:
                eps = self.net(x, k.to(obs.device), cond)
            x = scheduler.step(eps, k, x, generator=generator).prev_sample
            if trace is not None:
                trace.append((int(k), (x.clamp(-1, 1) * self.max_joint_step).clone()))
        return x.clamp(-1, 1) * self.max_joint_step

    def one_step(self, noise: torch.Tensor, cond: torch.Tensor, engine: str = "fast") -> torch.Tensor:
        """The network's output at the chain's last timestep (K - 1) for ``noise`` ``(B, T_p, 6)``
        and normalised observations ``cond`` ``(B, cond_dim)``: a one-step student's clean actions,
        normalised (not clipped). Differentiable with ``engine='eager'`` (its training)."""
        k = torch.full((1,), self.config.diffusion_steps - 1, device=noise.device)
        if engine == "fast":
            return Denoiser(self.net, cond, k)(noise, 0)
        if engine == "openvino":
            return self.openvino()(noise, k[0], cond)
        return self.net(noise, k.expand(noise.shape[0]), cond)
