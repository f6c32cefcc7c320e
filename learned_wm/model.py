"""The MLP world model s_{t+1} = f(s_t, a_t) and its differentiable multi-step rollout.

Residual form in normalized units: ``s_{t+1}[m] = s_t[m] + dscale * MLP(norm(s_t[m]), a_t)``
over the modeled entries ``m`` of the state vector (``config.modeled``); entries that are not
modeled (derived quantities such as relative poses, or quaternions with sign flips) are held
at their start value. The normalizer is a set of buffers, so it travels with the weights
(checkpoints: ``diffsim_guide.checkpoint``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn
from torch.nn import functional as F


@dataclass
class WorldModelConfig:
    state_dim: int
    action_dim: int
    modeled: tuple = ()  # indices of the state entries the model predicts; () = all
    hidden: int = 512
    layers: int = 4
    horizon: int = 16  # steps the model was trained to roll out (what it can predict)

    def __post_init__(self):
        self.modeled = tuple(int(i) for i in (self.modeled or range(self.state_dim)))
        if any(not 0 <= i < self.state_dim for i in self.modeled):
            raise ValueError(f"modeled indices must lie in [0, {self.state_dim})")


@dataclass
class _Folded:
    """The MLP's weights as the rollout uses them: the first layer's state half with the state
    normalization folded in (transposed), the hidden layers, the last layer times the change scale."""

    w_state_t: torch.Tensor
    hidden: list
    w_out: torch.Tensor
    b_out: torch.Tensor


def _steps(w: _Folded, u: torch.Tensor, act_term: torch.Tensor, keep: bool = False):
    """H residual steps over the centred modeled entries u [B, m]; act_term [B, H, hidden] is the
    first layer's action half with its bias. -> (u_1..u_H [B, H, m], per step the pre-activations
    of every Mish layer if ``keep``)."""
    out, pre = [], []
    for a_t in act_term.unbind(1):
        zs = [torch.addmm(a_t, u, w.w_state_t)]
        h = F.mish(zs[0])
        for weight, bias in w.hidden:
            zs.append(F.linear(h, weight, bias))
            h = F.mish(zs[-1])
        u = u + F.linear(h, w.w_out, w.b_out)
        out.append(u)
        if keep:
            pre.append(zs)
    return torch.stack(out, 1), pre


class _FrozenSteps(torch.autograd.Function):
    """``_steps`` with a hand-written backward for frozen weights: gradients flow to the start
    and the action terms only. At the batch of 1 that guidance uses, each step's cost is its
    count of tensor operations, and this backward needs 8 per step against autograd's ~16
    nodes; tests check it against autograd (learned_wm tests)."""

    @staticmethod
    def forward(ctx, u0, act_term, w: _Folded):
        with torch.no_grad():
            u, pre = _steps(w, u0, act_term, keep=True)
        ctx.w, ctx.pre = w, pre
        return u

    @staticmethod
    def backward(ctx, grad_u):  # [B, H, m]: dL/du_t for every output step
        w, pre = ctx.w, ctx.pre
        weights = [weight for weight, _ in w.hidden]
        g_act = []
        du = torch.zeros_like(grad_u[:, 0])
        for t in range(grad_u.shape[1] - 1, -1, -1):
            du = du + grad_u[:, t]  # u_{t+1} = u_t + last(h): du flows on unchanged and into the MLP
            gh = du @ w.w_out
            zs = pre[t]
            for i in range(len(zs) - 1, 0, -1):
                gh = torch.ops.aten.mish_backward(gh, zs[i]) @ weights[i - 1]
            gz = torch.ops.aten.mish_backward(gh, zs[0])
            g_act.append(gz)
            du = torch.addmm(du, gz, w.w_state_t.t())
        return du, torch.stack(g_act[::-1], 1), None


class WorldModel(nn.Module):
    idx: torch.Tensor  # buffers (register_buffer), typed for the checker
    s_mean: torch.Tensor
    s_std: torch.Tensor
    d_std: torch.Tensor
    net: nn.Sequential

    def __init__(self, config: WorldModelConfig):
        super().__init__()
        self.config = config
        m = len(config.modeled)
        self.register_buffer("idx", torch.tensor(config.modeled, dtype=torch.long))
        self.register_buffer("s_mean", torch.zeros(m))
        self.register_buffer("s_std", torch.ones(m))
        self.register_buffer("d_std", torch.ones(m))  # scale of one-step changes
        layers, d = [], m + config.action_dim
        for _ in range(config.layers):
            layers += [nn.Linear(d, config.hidden), nn.Mish()]
            d = config.hidden
        layers.append(nn.Linear(d, m))
        self.net = nn.Sequential(*layers)
        out = self.net[-1]
        assert isinstance(out, nn.Linear)
        nn.init.zeros_(out.weight)
        nn.init.zeros_(out.bias)

    @torch.no_grad()
    def fit_normalizer(self, states: torch.Tensor, next_states: torch.Tensor):
        """states, next_states: [N, D] transitions."""
        s = states[:, self.idx]
        d = next_states[:, self.idx] - s
        self.s_mean.copy_(s.mean(0))
        self.s_std.copy_(s.std(0).clamp(min=1e-6))
        self.d_std.copy_(d.std(0).clamp(min=1e-6))

    def step(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """state [B, D], action [B, A] -> next state [B, D]."""
        s = state[:, self.idx]
        x = torch.cat([(s - self.s_mean) / self.s_std, action], -1)
        nxt = s + self.net(x) * self.d_std
        return state.index_copy(1, self.idx, nxt)

    def rollout(self, start: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """start [B, D], actions [B, H, A] -> predicted states s_1..s_H [B, H, D].

        Differentiable w.r.t. the actions (and the start). The same function as ``step``
        applied H times, arranged for speed at small batches, where each step costs its
        number of tensor operations: the first layer's action half is applied to all H
        actions at once, the state normalization and the change scale are folded into the
        first and last layers, and the modeled entries are written back once at the end."""
        if actions.ndim != 3 or actions.shape[-1] != self.config.action_dim:
            raise ValueError(f"actions must be [B, H, {self.config.action_dim}], got {list(actions.shape)}")
        if start.ndim != 2 or start.shape[-1] != self.config.state_dim:
            raise ValueError(f"start must be [B, {self.config.state_dim}], got {list(start.shape)}")
        B, H = actions.shape[:2]
        start = start.expand(B, -1) if start.shape[0] == 1 else start
        layers = [m for m in self.net if isinstance(m, nn.Linear)]
        first, last = layers[0], layers[-1]
        m = len(self.config.modeled)
        folded = _Folded(w_state_t=(first.weight[:, :m] / self.s_std).t(),
                         hidden=[(layer.weight, layer.bias) for layer in layers[1:-1]],
                         w_out=last.weight * self.d_std[:, None], b_out=last.bias * self.d_std)
        act_term = F.linear(actions, first.weight[:, m:], first.bias)  # [B, H, hidden], all steps at once
        u0 = start[:, self.idx] - self.s_mean  # modeled entries, centred
        if any(p.requires_grad for p in self.parameters()):  # training: autograd through every operation
            u = _steps(folded, u0, act_term)[0]
        else:  # frozen weights (guidance): one node with a hand-written backward
            u = _FrozenSteps.apply(u0, act_term, folded)
        return start[:, None].expand(B, H, -1).index_copy(2, self.idx, u + self.s_mean)

    def normalized_error(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Per-entry squared error of modeled entries in units of the state's std: [..., m]."""
        return ((pred[..., self.idx] - target[..., self.idx]) / self.s_std) ** 2
