"""The Q-network of Table 2: 7 -> 300 -> 200 -> 300 -> 147 with tanh hidden layers.

It is split in two so that EQLM can take over the last layer:

* :meth:`QNetwork.features` is the final hidden layer output y of equation 3 (shape
  (n, 300)), the rows of H in equations 4 and 10;
* :attr:`QNetwork.head` is a linear layer *without bias*, whose weight transposed is the
  output-weight matrix beta (300 x 147) of equation 6, so that Q = H beta exactly. A bias
  would be an extra constant column of H; leaving it out keeps the pretrained network and
  the EQLM model the same function with no bookkeeping (a documented choice: the paper
  does not say).

Initialisation (a choice; the authors used TensorFlow/Keras): Glorot-uniform weights and
zero biases, drawn from an explicit ``torch.Generator``.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from lander.sim.env import N_ACTIONS

N_OBS = 7


class QNetwork(nn.Module):
    """Multilayer Q-network with a bias-free linear head (beta of eq 6)."""

    def __init__(
        self,
        hidden: tuple[int, ...] = (300, 200, 300),
        n_obs: int = N_OBS,
        n_actions: int = N_ACTIONS,
        generator: torch.Generator | None = None,
        init: str = "glorot",
    ):
        super().__init__()
        layers: list[nn.Module] = []
        width = n_obs
        for h in hidden:
            layers += [nn.Linear(width, h), nn.Tanh()]
            width = h
        self.body = nn.Sequential(*layers)
        self.head = nn.Linear(width, n_actions, bias=False)
        self.n_features = width
        self.n_actions = n_actions
        self.reset_parameters(generator, init)

    @torch.no_grad()
    def reset_parameters(self, generator: torch.Generator | None, init: str = "glorot") -> None:
        """Zero biases and, from ``generator``, weights Glorot-uniform (``init='glorot'``,
        Keras's default) or uniform in [0, 0.1] (``'uniform_0_0.1'``, the authors' public
        code, ``dqn.init``)."""
        if init not in ("glorot", "uniform_0_0.1"):
            raise ValueError(f"unknown init {init!r}: 'glorot' or 'uniform_0_0.1'")
        for m in self.modules():
            if isinstance(m, nn.Linear):
                fan_out, fan_in = m.weight.shape
                bound = (6.0 / (fan_in + fan_out)) ** 0.5
                if init == "glorot":
                    m.weight.uniform_(-bound, bound, generator=generator)
                else:
                    m.weight.uniform_(0.0, 0.1, generator=generator)
                if m.bias is not None:
                    m.bias.zero_()

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        """Final hidden layer output y (eq 3), shape (n, 300), for scaled observations."""
        return self.body(obs)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Q-values for all 147 actions, shape (n, 147)."""
        return self.head(self.body(obs))

    def beta(self) -> np.ndarray:
        """The output weights beta (n_features x n_actions) as a float64 numpy array."""
        return self.head.weight.detach().double().numpy().T.copy()

    @torch.no_grad()
    def set_beta(self, beta: np.ndarray) -> None:
        """Assign output weights beta (n_features x n_actions)."""
        b = np.asarray(beta)
        if b.shape != (self.n_features, self.n_actions):
            raise ValueError(f"beta must be {(self.n_features, self.n_actions)}, got {b.shape}")
        if not np.all(np.isfinite(b)):
            raise ValueError("beta has non-finite entries")
        self.head.weight.copy_(torch.from_numpy(b.T.astype(np.float32)))


def feature_function(net: QNetwork):
    """A numpy -> numpy function computing features (float64) of scaled observations."""

    @torch.no_grad()
    def f(obs: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32))
        return net.features(x).double().numpy()

    return f


def linear_layers(net: QNetwork) -> list[nn.Linear]:
    return [m for m in net.body if isinstance(m, nn.Linear)]


@torch.no_grad()
def body_activations(net: QNetwork, obs: torch.Tensor) -> list[torch.Tensor]:
    """The input and every hidden layer's output (eq 3) for scaled observations ``obs``.

    The same operations as ``net.body(obs)`` (``addmm`` then ``tanh``), without the module
    call machinery, and with ``tanh`` applied in place on the product's own buffer: the
    values are bitwise those of ``net.body`` (``tests/test_dqn.py`` checks it).
    """
    acts = [obs]
    for lin in linear_layers(net):
        acts.append(torch.addmm(lin.bias, acts[-1], lin.weight.T).tanh_())
    return acts


@torch.no_grad()
def max_q(net: QNetwork, obs: torch.Tensor) -> torch.Tensor:
    """max_a Q(s, a) for each row of ``obs`` (the target of eq 1), bitwise equal to
    ``net(obs).max(dim=1).values``."""
    top = body_activations(net, obs)[-1]
    return torch.mm(top, net.head.weight.T).amax(dim=1)


@torch.no_grad()
def greedy_actions(net: QNetwork, obs: torch.Tensor) -> torch.Tensor:
    """argmax_a Q(s, a) for each row of ``obs``, bitwise ``net(obs).argmax(dim=1)``."""
    top = body_activations(net, obs)[-1]
    return torch.mm(top, net.head.weight.T).argmax(dim=1)


def _one_minus_square(a: torch.Tensor) -> torch.Tensor:
    """1 - a^2 (the tanh derivative) in one new buffer: -(a a) + 1 rounds exactly as 1 - a a."""
    return (a * a).neg_().add_(1.0)


@torch.no_grad()
def squared_td_loss_backward(
    net: QNetwork,
    obs: torch.Tensor,
    action: torch.Tensor,
    y: torch.Tensor,
    reduction: str = "mean",
) -> torch.Tensor:
    """Mean squared TD error (eq 2) of Q(s, a) against targets y (``reduction='sum'``: the
    sum, as the authors' QLearn), with its gradient written into every parameter's
    ``.grad``; returns the loss.

    A hand-written backward pass for the tanh MLP: only Q(s, a) of the taken action enters
    the loss, so the head's forward and backward products shrink to gathers of the taken
    actions' rows (a (k, 300) product instead of two (k, 300, 147) matrix products), and
    there is no autograd graph to build. ``tests/test_dqn.py`` checks it against autograd.

    Speed without changing a bit: the gradients are written into each parameter's existing
    ``.grad`` buffer (``out=``), and the elementwise steps run in place on buffers this
    function owns; every value is the same IEEE operation on the same operands as the plain
    formulas (``a * b`` is ``b * a``; ``-(x) + 1`` rounds as ``1 - x``).
    """
    linears = linear_layers(net)
    acts = body_activations(net, obs)
    top = acts[-1]
    w_rows = net.head.weight[action]  # (k, n_features): the taken actions' output weights
    q = (top * w_rows).sum(dim=1)
    err = q - y
    if reduction == "mean":
        loss = torch.mean(err * err)
        g = (2.0 / err.numel()) * err  # dL/dQ(s, a)
    elif reduction == "sum":
        loss = torch.sum(err * err)
        g = 2.0 * err
    else:
        raise ValueError(f"unknown loss reduction {reduction!r}: 'mean' or 'sum'")

    _grad_buffer(net.head.weight).zero_().index_add_(0, action, g[:, None] * top)
    delta = w_rows.mul_(g[:, None]).mul_(_one_minus_square(top))  # dL/dz, last hidden layer
    for i in range(len(linears) - 1, -1, -1):
        lin = linears[i]
        torch.mm(delta.T, acts[i], out=_grad_buffer(lin.weight))
        torch.sum(delta, dim=0, out=_grad_buffer(lin.bias))
        if i > 0:
            delta = torch.mm(delta, lin.weight).mul_(_one_minus_square(acts[i]))
    return loss


def _grad_buffer(p: torch.Tensor) -> torch.Tensor:
    """``p``'s gradient buffer, made once; the caller overwrites every entry."""
    if p.grad is None or p.grad.shape != p.shape:
        p.grad = torch.empty_like(p)
    return p.grad
