"""Networks whose heads are batched as tensors: one matmul per layer for all heads, never a Python loop.

`EnsembleLinear` is the single building block for every head dimension in this package (actor heads,
TD3's twin critics, DBDDPG's critic heads). A layer with ensemble size 1 acts as a shared layer: its
output broadcasts against the heads of the next layer.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn


class EnsembleLinear(nn.Module):
    """`E` independent linear maps: weight `[E, in, out]`, bias `[E, 1, out]` (as CORL's VectorizedLinear).

    Input `[..., B, in]` with leading dims broadcastable to `[E]` (e.g. `[B, in]` for "every member sees
    the same batch", `[E, B, in]` for "member e sees its own batch"); output `[E, B, out]` (more leading
    dims broadcast as in `torch.matmul`). Initialisation equals `nn.Linear`'s in distribution:
    weight and bias ~ U(-1/sqrt(in), 1/sqrt(in)).
    """

    def __init__(self, ensemble_size: int, in_features: int, out_features: int, generator: torch.Generator | None = None):
        super().__init__()
        self.ensemble_size, self.in_features, self.out_features = ensemble_size, in_features, out_features
        bound = 1.0 / math.sqrt(in_features)  # nn.Linear: kaiming_uniform(a=sqrt(5)) -> 1/sqrt(fan_in)
        self.weight = nn.Parameter(torch.empty(ensemble_size, in_features, out_features).uniform_(-bound, bound, generator=generator))
        self.bias = nn.Parameter(torch.empty(ensemble_size, 1, out_features).uniform_(-bound, bound, generator=generator))

    def forward(self, x: torch.Tensor, members: slice | None = None) -> torch.Tensor:
        """`members` selects a contiguous subset of the ensemble (e.g. `slice(0, 1)` for Q1 only)."""
        return ensemble_linear(x, *_operands(self), members)

    def extra_repr(self) -> str:
        return f"ensemble_size={self.ensemble_size}, in_features={self.in_features}, out_features={self.out_features}"


def ensemble_linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, members: slice | None = None) -> torch.Tensor:
    """`EnsembleLinear.forward` on explicit operands (the networks below call it without the module-call overhead)."""
    if members is not None:
        weight, bias = weight[members], bias[members]
    members_n = weight.shape[0]
    if x.dim() == 2 and members_n == 1:  # one member, one batch: one GEMM into a fresh [1, B, out] tensor.
        # Not `addmm(...).unsqueeze(0)`: callers apply relu_ in place, and an in-place op on a view makes
        # autograd's backward clone, zero-fill and copy the whole activation (CopySlices).
        return torch.baddbmm(bias, x.unsqueeze(0), weight)
    if x.dim() == 2 or (x.dim() == 3 and x.shape[0] == 1):  # a batch shared by all members: stride-0 expand, no copy
        x = x.expand(members_n, *x.shape[-2:])
    if x.dim() == 3 and x.shape[0] == members_n:
        return torch.baddbmm(bias, x, weight)  # [E, B, out], bias add fused
    return torch.matmul(x, weight) + bias  # broadcast [B, in] or [1, B, in] against [E, in, out]


def _layers(modules: nn.ModuleList) -> list[EnsembleLinear]:
    """The layers of a ModuleList as a plain list. `modules[:-1]` would build a new ModuleList (8.5 us here)."""
    return list(modules._modules.values())


def _operands(layer: EnsembleLinear) -> tuple[torch.Tensor, torch.Tensor]:
    """`(layer.weight, layer.bias)` read from the live parameter dict: the same objects without nn.Module's
    `__getattr__`, which costs 0.5 us per name warm and about 2.5 us once a Multi-TD3 action has streamed its
    2.6 MB of head weights through the L2 cache (12 names per action). Always current: no cache to go stale."""
    params = layer._parameters
    return params["weight"], params["bias"]


def _check_hidden(hidden: Sequence[int]) -> list[int]:
    hidden = [int(h) for h in hidden]
    if not hidden or any(h < 1 for h in hidden):
        raise ValueError(f"hidden={hidden}: need at least one layer, each of width >= 1")
    return hidden


class MultiHeadActor(nn.Module):
    """Deterministic actor with `n_heads` heads; the first `shared_layers` hidden layers are shared.

    `forward(obs [B, S]) -> actions [N, B, A]`, tanh scaled to `[low, high]`. With `n_heads = 1` every
    layer has ensemble size 1 whatever `shared_layers` is, so the parameters of a one-head actor are
    laid out identically for TD3, DDPG, Multi-TD3 and DBDDPG.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int], n_heads: int, shared_layers: int,
                 action_low: torch.Tensor, action_high: torch.Tensor, generator: torch.Generator | None = None):
        super().__init__()
        hidden = _check_hidden(hidden)
        if not 0 <= shared_layers <= len(hidden):
            raise ValueError(f"shared_layers={shared_layers}: must be between 0 and len(hidden)={len(hidden)}")
        widths = [obs_dim, *hidden, act_dim]
        self.n_heads = n_heads
        self.layers = nn.ModuleList(
            EnsembleLinear(1 if i < shared_layers else n_heads, widths[i], widths[i + 1], generator)
            for i in range(len(widths) - 1)
        )
        self.register_buffer("action_center", (action_high + action_low) / 2)
        self.register_buffer("action_scale", (action_high - action_low) / 2)
        self.shared_grad_scale = 1.0  # set by Multi-TD3's option; 1.0 = the sum of head gradients (Eq. 6)

    def forward(self, obs: torch.Tensor, head: int | None = None) -> torch.Tensor:
        """All heads `[N, B, A]`, or only `head` (`[1, B, A]`) without computing the others."""
        *hidden, last = _layers(self._modules["layers"])
        h = obs
        for layer, following in zip(hidden, [*hidden[1:], last]):
            members = None if layer.ensemble_size == 1 or head is None else slice(head, head + 1)
            h = torch.relu_(ensemble_linear(h, *_operands(layer), members))  # in place: a linear's backward never needs its output
            boundary = layer.ensemble_size == 1 and following.ensemble_size > 1  # the heads' gradients join here, once
            if boundary and self.shared_grad_scale != 1.0 and h.requires_grad:
                h = h * self.shared_grad_scale + h.detach() * (1.0 - self.shared_grad_scale)  # scales grad only
        out = ensemble_linear(h, *_operands(last), None if head is None else slice(head, head + 1)).float()  # never shared; fp32 under bf16
        buffers = self._buffers
        return buffers["action_center"] + buffers["action_scale"] * torch.tanh(out)

    def act_one(self, obs: torch.Tensor, head: int | None = None) -> torch.Tensor:
        """`forward(obs[None], head)[:, 0]` for one state `[S]` -> `[N or 1, A]`, the acting path (no autograd).

        The same kernels on the same shapes as `forward`, so the result is bitwise equal (tests check it), minus
        the per-layer module calls and shape dispatch, which dominate the cost of a single state.
        """
        layers = _layers(self._modules["layers"])
        h = obs[None, None]  # [1, 1, S]
        last = len(layers) - 1
        for i, layer in enumerate(layers):
            weight, bias = _operands(layer)
            if head is not None and layer.ensemble_size > 1:
                weight, bias = weight[head:head + 1], bias[head:head + 1]
            if h.shape[0] != weight.shape[0]:
                h = h.expand(weight.shape[0], 1, h.shape[-1])  # a shared layer's output feeds every head
            h = torch.baddbmm(bias, h, weight)
            if i < last:
                h.relu_()
        buffers = self._buffers
        return (buffers["action_center"] + buffers["action_scale"] * torch.tanh(h))[:, 0]


class EnsembleCritic(nn.Module):
    """`n_members` Q-networks over the concatenated `(s, a)` input (Fujimoto's TD3 layout).

    `forward(obs [..., B, S], act [..., B, A]) -> Q [E, ..., B]`; leading dims of the inputs (e.g. one
    action set per actor head, `[N, B, A]`) are folded into the batch so that all members score all of
    them in one call.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int], n_members: int, generator: torch.Generator | None = None):
        super().__init__()
        widths = [obs_dim + act_dim, *_check_hidden(hidden), 1]
        self.layers = nn.ModuleList(EnsembleLinear(n_members, widths[i], widths[i + 1], generator) for i in range(len(widths) - 1))

    def forward(self, obs: torch.Tensor, act: torch.Tensor, members: slice | None = None) -> torch.Tensor:
        lead = obs.shape[:-1] if obs.shape[:-1] == act.shape[:-1] else torch.broadcast_shapes(obs.shape[:-1], act.shape[:-1])  # 10 us
        x = torch.cat([obs.expand(*lead, obs.shape[-1]), act.expand(*lead, act.shape[-1])], dim=-1).reshape(-1, obs.shape[-1] + act.shape[-1])
        *hidden, last = _layers(self._modules["layers"])
        for layer in hidden:
            x = torch.relu_(ensemble_linear(x, *_operands(layer), members))
        return ensemble_linear(x, *_operands(last), members).float().reshape(-1, *lead)  # [E, *lead], fp32 under bf16 autocast

    def q1(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """The first member's Q alone, `[*lead]` (TD3's actor loss and Multi-TD3's Eq. 4 read Q1 only); the other members
        are not computed."""
        return self.forward(obs, act, members=slice(0, 1))[0]

    def q_one(self, obs: torch.Tensor, act: torch.Tensor, member: int) -> torch.Tensor:
        """Member `member`'s Q of one state `[S]` under `M` actions `[M, A]` -> `[M]`, the acting path (no autograd).

        Bitwise equal to `forward(obs[None], act[:, None], members=slice(member, member + 1))[0, :, 0]`.
        """
        layers = _layers(self._modules["layers"])
        x = torch.cat([obs.expand(act.shape[0], obs.shape[-1]), act], dim=-1)[None]  # [1, M, S + A]
        last = len(layers) - 1
        for i, layer in enumerate(layers):
            weight, bias = _operands(layer)
            x = torch.baddbmm(bias[member:member + 1], x, weight[member:member + 1])
            if i < last:
                x.relu_()
        return x[0, :, 0]


class LateActionCritic(nn.Module):
    """K-head critic whose action input joins at the second layer (Lillicrap et al.; docs/method.md#dbddpg).

    A shared state layer `S -> hidden[0]` feeds K heads `[features(s), a] -> hidden[1:] -> 1`.
    `forward(obs [B, S], act)`: with `act [K, B, A]` head k scores its own action (`-> [K, B]`); with
    `act [B, A]` or `[M, B, A]` every head scores every action (`-> [K, B]` or `[K, M, B]`, the K x M matrix
    of DBDDPG's action selection) from one pass of the shared layer.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int], n_heads: int, generator: torch.Generator | None = None):
        super().__init__()
        hidden = _check_hidden(hidden)
        if len(hidden) < 2:
            raise ValueError(f"hidden={hidden}: the late-action critic needs at least two hidden layers")
        self.n_heads = n_heads
        self.state_layer = EnsembleLinear(1, obs_dim, hidden[0], generator)
        widths = [hidden[0] + act_dim, *hidden[1:], 1]
        self.head_layers = nn.ModuleList(EnsembleLinear(n_heads, widths[i], widths[i + 1], generator) for i in range(len(widths) - 1))

    def forward(self, obs: torch.Tensor, act: torch.Tensor, paired: bool = False) -> torch.Tensor:
        feat = torch.relu_(ensemble_linear(obs, *_operands(self._modules["state_layer"])))[0]  # [B, H0]
        if paired:  # act [K, B, A]: head k on its own proposal
            x = torch.cat([feat.expand(act.shape[0], *feat.shape), act], dim=-1)  # [K, B, H0 + A]
            lead = act.shape[1:-1]
        else:  # every head on every proposal
            lead = act.shape[:-1]
            x = torch.cat([feat.expand(*lead, feat.shape[-1]), act], dim=-1).reshape(-1, feat.shape[-1] + act.shape[-1])
        *hidden, last = _layers(self._modules["head_layers"])
        for layer in hidden:
            x = torch.relu_(ensemble_linear(x, *_operands(layer)))
        return ensemble_linear(x, *_operands(last)).float().reshape(self.n_heads, *lead)


def polyak_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """theta' <- (1 - tau) theta' + tau theta, for all tensors at once (LeanRL's `lerp_`)."""
    with torch.no_grad():
        torch._foreach_lerp_(list(target.parameters()), list(source.parameters()), tau)
