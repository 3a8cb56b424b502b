"""The UNet evaluated for sampling: the same network and weights as :mod:`dgmap.models.unet`,
arranged so that one sampling call does no work twice.

Three things the eager module repeats at every denoising step, done here once per call:

- **FiLM terms.** Each residual block's FiLM is ``Linear(Mish(cat(step_emb(k), obs)))``. Mish
  acts elementwise, so the linear splits into a step part and an observation part: the
  observation part (every row, every block) is computed once per sampling call, the step part
  once per timestep for all rows. The eager module recomputes both, for every row, at every step.
- **Mish.** ``x * tanh(softplus(x))`` equals ``x * n (n + 2) / (n (n + 2) + 2)`` with
  ``n = exp(x)``: one exponential and a division, in place, against torch's Mish kernel
  (2.9x faster on a 2-core AVX-512 machine, ``python bench/sampling.py``).
- **The step encoder** runs once per timestep, not per row.

And for the narrow networks of the cpu profile on the CPU (at most :data:`TWO_D_MAX_CHANNELS`
channels), the convolutions run as 2-D ones over a height of 1 in channels-last memory, with
their kernels reordered once per network (kept until its weights change): oneDNN's 2-D kernels
are faster there (``python bench/engines.py``); for the paper's 1024-channel network they are
much slower, and it keeps the 1-D layers.

Everything else (GroupNorm, the skips, the layers' weights) is the module's own. Outputs equal
the eager module within float32 rounding (``tests/test_engine.py``: at most 1e-4 absolute on the
predicted noise, whose entries are of order 1).

The alternatives measured against it (jit trace + freeze, bf16 autocast, torch.compile, ONNX
Runtime) are in ``python bench/engines.py`` and docs/models.md, "The sampling engine".
"""

from __future__ import annotations

import warnings
import weakref

import torch
import torch.nn.functional as F

from dgmap.models.unet import ConditionalUnet1D, ConvBlock, FiLMResidualBlock

_MISH_LINEAR = 20.0
"""Above this, Mish(x) = x to float32 precision (softplus's own threshold)."""
TWO_D_MAX_CHANNELS = 256
"""The 2-D channels-last layout is used on the CPU for networks no wider than this (the cpu
profile's): there oneDNN's 2-D kernels beat the 1-D ones, while for the paper's network (1024
channels) they took 1.6x as long as eager torch (``python bench/sampling.py``)."""


def mish(x: torch.Tensor) -> torch.Tensor:
    """Mish by one exponential: ``x * m / (m + 2)`` with ``m = n (n + 2)``, ``n = exp(x)``
    (exp clamped at 20, where the ratio is 1 in float32). A new tensor; ``x`` is not changed."""
    n = torch.exp(x.clamp(max=_MISH_LINEAR))
    n.mul_(n + 2)
    d = n + 2
    return n.div_(d).mul_(x)


class _Prepared:
    """What one sampling call needs of a network beyond its input, made once per network and
    remade when a weight is replaced or changed in place (training, load_state_dict): its FiLM
    blocks and convolutions, every FiLM linear split at the step width and joined across blocks,
    and each convolution's 2-D channels-last kernel. Remade at every call it takes
    5.7 ms against 1.5 kept at 40 rows (``python bench/engines.py``, 2 threads), next to a
    one-step student's 20-35 ms pass."""

    def __init__(self, net: ConditionalUnet1D):
        self.blocks: list[FiLMResidualBlock] = [m for m in net.modules() if isinstance(m, FiLMResidualBlock)]
        self.convs = [m for m in net.modules() if isinstance(m, (torch.nn.Conv1d, torch.nn.ConvTranspose1d))]
        self.linears = [block.film[1] for block in self.blocks]
        self.sizes = [m.out_features for m in self.linears]
        self.max_channels = max(m.out_channels for m in self.convs)
        self.key, self.width, self._kernels = None, None, None

    def refresh(self, width: int) -> None:
        tensors = [t for m in self.convs + self.linears for t in (m.weight, m.bias) if t is not None]
        key = tuple((t.data_ptr(), t._version) for t in tensors)
        if key == self.key and width == self.width:
            return
        with torch.no_grad():
            w = torch.cat([m.weight.detach() for m in self.linears])       # (sum 2C, width + cond)
            self.w_step, self.w_obs = w[:, :width].T.contiguous(), w[:, width:].T.contiguous()
            self.bias = torch.cat([m.bias.detach() for m in self.linears])
        self.key, self.width, self._kernels = key, width, None

    def kernels_2d(self) -> dict:
        """Each convolution's weight as a 2-D kernel over a height of 1, channels-last."""
        if self._kernels is None:
            with torch.no_grad():
                self._kernels = {m: m.weight.detach().unsqueeze(2).contiguous(memory_format=torch.channels_last)
                                 for m in self.convs}
        return self._kernels


_PREPARED: "weakref.WeakKeyDictionary[torch.nn.Module, _Prepared]" = weakref.WeakKeyDictionary()


def _prepared(net: ConditionalUnet1D, width: int) -> _Prepared:
    got = _PREPARED.get(net)
    if got is None:
        got = _PREPARED[net] = _Prepared(net)
    got.refresh(width)
    return got


class Denoiser:
    """The noise predictor for one sampling call: fixed observations ``cond`` ``(R, cond_dim)``
    (already normalised) and the call's ``timesteps`` ``(S,)``; ``denoiser(x, s)`` is
    ``net(x, timesteps[s], cond)`` for ``x`` ``(R, T, A)``."""

    def __init__(self, net: ConditionalUnet1D, cond: torch.Tensor, timesteps: torch.Tensor):
        self.net = net
        with torch.no_grad():
            steps = mish(net.step_encoder(timesteps.reshape(-1)))        # (S, step_dim)
            prep = _prepared(net, steps.shape[1])
            self.blocks = prep.blocks
            # every block's observation part in one product, its step part in another
            self._obs_terms = torch.addmm(prep.bias, mish(cond), prep.w_obs).split(prep.sizes, dim=1)  # (R, 2C) each
            self._step_terms = (steps @ prep.w_step).split(prep.sizes, dim=1)                          # (S, 2C) each
        # every kernel as a 2-D one over a height of 1, in channels-last memory: made once per
        # network rather than reordered by every convolution of every step
        self.two_d = cond.device.type == "cpu" and prep.max_channels <= TWO_D_MAX_CHANNELS
        self._kernels = prep.kernels_2d() if self.two_d else {}
        self._film: dict[FiLMResidualBlock, tuple[torch.Tensor, torch.Tensor]] = {}

    @torch.no_grad()
    def __call__(self, x: torch.Tensor, s: int) -> torch.Tensor:
        for block, obs, step in zip(self.blocks, self._obs_terms, self._step_terms):
            film = (obs + step[s])[..., None, None] if self.two_d else (obs + step[s])[..., None]
            self._film[block] = film.chunk(2, dim=1)
        net = self.net
        h = x.transpose(1, 2)
        if self.two_d:  # (R, C, 1, T) in channels-last memory
            h = h.unsqueeze(2).contiguous(memory_format=torch.channels_last)
        skips = []
        for first, second, down in net.down:
            h = self._block(second, self._block(first, h))
            skips.append(h)
            h = self._layer(down, h)
        for block in net.mid:
            h = self._block(block, h)
        for first, second, up in net.up:
            h = torch.cat([h, skips.pop()], dim=1)
            h = self._layer(up, self._block(second, self._block(first, h)))
        head, out = net.final
        h = self._layer(out, self._conv_block(head, h))
        return (h.squeeze(2) if self.two_d else h).transpose(1, 2).contiguous()

    def _block(self, block: FiLMResidualBlock, x: torch.Tensor) -> torch.Tensor:
        scale, bias = self._film[block]
        h = torch.addcmul(bias, self._conv_block(block.first, x), scale)
        return self._conv_block(block.second, h).add_(self._layer(block.skip, x))

    def _conv_block(self, block: ConvBlock, x: torch.Tensor) -> torch.Tensor:
        conv, norm, _ = block
        return mish(F.group_norm(self._layer(conv, x), norm.num_groups, norm.weight, norm.bias,
                                 norm.eps))

    def _layer(self, layer: torch.nn.Module, x: torch.Tensor) -> torch.Tensor:
        """A UNet layer (Conv1d, ConvTranspose1d or Identity) on ``x``: the module itself, or (in
        the 2-D layout, ``x`` ``(R, C, 1, T)``) the 2-D layer over a height of 1 with its kernel."""
        if isinstance(layer, torch.nn.Identity) or not self.two_d:
            return layer(x)
        return _conv2d(layer, self._kernels[layer], x)


def _conv2d(layer: torch.nn.Module, kernel: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """``layer`` (Conv1d or ConvTranspose1d) with ``kernel`` (its weight, 2-D) on ``x``."""
    stride, padding = (1, layer.stride[0]), (0, layer.padding[0])
    if isinstance(layer, torch.nn.ConvTranspose1d):
        return F.conv_transpose2d(x, kernel, layer.bias, stride, padding,
                                  (0, layer.output_padding[0]), layer.groups, (1, layer.dilation[0]))
    return F.conv2d(x, kernel, layer.bias, stride, padding, (1, layer.dilation[0]), layer.groups)


class _MishFunction(torch.autograd.Function):
    """:func:`mish` with its gradient by the same exponential, for training:
    ``d/dx x tanh(softplus(x)) = t + x (1 - t^2) sigmoid(x)``, ``t = tanh(softplus(x))``."""

    @staticmethod
    def forward(ctx, x):
        ctx.save_for_backward(x)
        return mish(x)

    @staticmethod
    def backward(ctx, grad):
        (x,) = ctx.saved_tensors
        n = torch.exp(x.clamp(max=_MISH_LINEAR))
        sig = n / (n + 1)
        n.mul_(n + 2)
        t = n.div_(n + 2)                                      # tanh(softplus(x))
        return grad * torch.addcmul(t, x * sig, 1 - t * t)


class Mish(torch.nn.Module):
    """``nn.Mish`` by :func:`mish`, gradient included (no parameters: a drop-in replacement).
    Measured for training and not taken there: at batch 256 its backward is slower than torch's
    fused one and the step gains nothing (``python bench/training.py``)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return _MishFunction.apply(x)


def use_fast_mish(module: torch.nn.Module) -> torch.nn.Module:
    """Replace every ``nn.Mish`` inside ``module`` by :class:`Mish`, in place (the weights and
    the state dict are unchanged); returns ``module``."""
    for name, child in module.named_children():
        if isinstance(child, torch.nn.Mish):
            setattr(module, name, Mish())
        else:
            use_fast_mish(child)
    return module


OPENVINO_HINT = "pip install openvino==2026.4.1"


class OpenVINONet:
    """The network run by OpenVINO's CPU plugin in fp32 (``engine='openvino'``): converted from
    the torch module once (dynamic rows), compiled once per thread count. Outputs equal the eager
    module within float32 rounding (``tests/test_engine.py``). OpenVINO is optional: without it
    this raises ImportError naming the package."""

    def __init__(self, net: ConditionalUnet1D, horizon: int, action_dim: int, cond_dim: int):
        try:
            import openvino as ov
        except ImportError as e:  # pragma: no cover - depends on the environment
            raise ImportError(f"engine 'openvino' needs the openvino package ({OPENVINO_HINT})") from e
        self._ov = ov
        x = torch.zeros(2, horizon, action_dim)
        k = torch.zeros(2, dtype=torch.long)
        c = torch.zeros(2, cond_dim)
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the converter's trace warns about torch.jit's future
            self.model = ov.convert_model(net, example_input=(x, k, c), input=[
                ([-1, horizon, action_dim], ov.Type.f32), ([-1], ov.Type.i64), ([-1, cond_dim], ov.Type.f32)])
        self._requests: dict[int, object] = {}

    def _request(self, threads: int):
        if threads not in self._requests:
            compiled = self._ov.compile_model(self.model, "CPU", {
                "INFERENCE_NUM_THREADS": threads, "INFERENCE_PRECISION_HINT": "f32"})
            self._requests[threads] = compiled.create_infer_request()
        return self._requests[threads]

    def __call__(self, x: torch.Tensor, k: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """The predicted noise ``(R, T, A)`` for ``x`` ``(R, T, A)`` at timestep ``k`` (a scalar
        tensor) and normalised observations ``cond`` ``(R, cond_dim)``, with torch's thread count."""
        rows = x.shape[0]
        req = self._request(torch.get_num_threads())
        out = req.infer([x.float().numpy(), k.reshape(1).expand(rows).to(torch.long).numpy(),
                         cond.float().numpy()])[0]
        return torch.from_numpy(out.copy()).to(x.dtype)
