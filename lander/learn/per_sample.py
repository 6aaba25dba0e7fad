"""One optimiser step per sampled experience, as the authors' public code takes them, at
the cost of one step per minibatch: the mean-field stand-in of the sensitivity stage.

The authors' Q-network agent (strath-ace/smart-ml, ``ELM-RL/qnet_agent.py``) loops over
the minibatch and takes one RMSProp step per experience: n = 200 steps per environment
step, which at batch size 1 (200 passes over all 167,000 weights) costs far more than
our update. Their sum of steps, with
every gradient g_i taken at the minibatch's starting weights (first order), is

    dp = -lr sum_i g_i / (sqrt(v_i) + eps),    v_i = rho v_(i-1) + (1 - rho) g_i^2.

With rho = 0.9 the mean square forgets its start within ~20 of the 200 samples and then
tracks the per-sample squared gradients, so the stand-in replaces every v_i by their
minibatch mean m2 = (1/n) sum_i g_i^2:

    dp = -lr sum_i g_i / (sqrt(m2) + eps)        (TF1's RMSProp: / sqrt(m2 + eps)).

Both sums come from one backward pass: for a linear layer with inputs a_i and output
gradients delta_i, sum_i g_i = delta^T a and sum_i g_i^2 = (delta^2)^T (a^2) (the
elementwise squares), one extra product per layer. What the stand-in keeps is the step's
size: each coordinate moves by about lr x n x (mean gradient / RMS per-sample gradient),
the signal-to-noise ratio of the minibatch, not lr x n whatever the noise, as one step of
n x lr would (:func:`stand_in_fidelity` measures both against the authors' loop). What it
loses is the weights' motion within the loop and the order of the samples; taking it in
chunks (:func:`per_sample_update`), each at the weights the last left, gives back part of
the motion.
"""

from __future__ import annotations

import copy
import math

import torch

from lander.learn.qnet import QNetwork, body_activations, linear_layers
from lander.learn.tf1_rmsprop import TF1RMSprop


@torch.no_grad()
def per_sample_moments(
    net: QNetwork, acts: list[torch.Tensor], dq: torch.Tensor
) -> dict[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
    """For every parameter p of ``net``: (sum_i g_i, sum_i g_i^2), the sum over the rows of
    a minibatch of the per-sample gradient of a loss whose derivative with respect to row
    i's 147 Q-values is ``dq[i]`` (shape (n, 147)), and of its elementwise square; ``acts``
    are the minibatch's :func:`~lander.learn.qnet.body_activations`."""
    linears = linear_layers(net)
    top = acts[-1]
    out = {net.head.weight: (dq.T @ top, (dq * dq).T @ (top * top))}
    delta = (dq @ net.head.weight) * (1.0 - top * top)
    for i in range(len(linears) - 1, -1, -1):
        lin, a = linears[i], acts[i]
        d2 = delta * delta
        out[lin.weight] = (delta.T @ a, d2.T @ (a * a))
        out[lin.bias] = (delta.sum(dim=0), d2.sum(dim=0))
        if i > 0:
            delta = (delta @ lin.weight) * (1.0 - a * a)
    return out


@torch.no_grad()
def mean_field_step(
    optimizer: torch.optim.Optimizer,
    moments: dict[torch.Tensor, tuple[torch.Tensor, torch.Tensor]],
    n: int,
) -> None:
    """Apply the stand-in of ``n`` per-sample RMSProp steps (module docstring) to the
    parameters of ``optimizer`` (torch's RMSprop, Keras's rule, or :class:`TF1RMSprop`,
    whose eps sits inside the root), from the ``moments`` of :func:`per_sample_moments`
    (their buffers are overwritten).

    The optimiser's mean square is not read: after 200 samples at rho = 0.9 the loop has
    forgotten it (rho^200 < 1e-9), and within the loop it is replaced by m2. It is not
    written either, so the optimiser's state stays empty in this variant's checkpoints.
    A non-finite gradient makes a non-finite loss on the next update, which the training
    loop refuses (:class:`lander.learn.dqn.TrainingDiverged`).
    """
    tf1 = isinstance(optimizer, TF1RMSprop)
    if not tf1 and not isinstance(optimizer, torch.optim.RMSprop):
        raise ValueError(f"the per-sample stand-in needs RMSProp, not {type(optimizer).__name__}")
    root_n = math.sqrt(n)
    for group in optimizer.param_groups:
        params = list(group["params"])
        totals = [moments[p][0] for p in params]
        squares = [moments[p][1] for p in params]
        # lr g / (sqrt(m2) + eps) = lr sqrt(n) g / (sqrt(sum g^2) + eps sqrt(n)); TF1:
        # lr g / sqrt(m2 + eps) = lr sqrt(n) g / sqrt(sum g^2 + n eps)
        if tf1:
            torch._foreach_add_(squares, n * group["eps"])
            torch._foreach_sqrt_(squares)
        else:
            torch._foreach_sqrt_(squares)
            torch._foreach_add_(squares, group["eps"] * root_n)
        torch._foreach_addcdiv_(params, totals, squares, value=-group["lr"] * root_n)


@torch.no_grad()
def per_sample_update(
    net: QNetwork,
    optimizer: torch.optim.Optimizer,
    obs: torch.Tensor,
    action: torch.Tensor,
    y: torch.Tensor,
    chunks: int,
    target_q: torch.Tensor | None = None,
) -> torch.Tensor:
    """The stand-in for one step per row of the minibatch, taken as ``chunks`` mean-field
    steps in turn (rows c, c + m, c + 2m, ...: agent and demonstration rows alike), each at
    the weights the previous left. Each row's loss is eq 2's squared TD error of the taken
    action against ``y``, or, given ``target_q`` (the target network's 147 Q(s) per row),
    the authors' vector error: the squared errors against ``target_q`` with the taken
    entry replaced by ``y``, summed over the actions. Returns the mean of each row's loss
    as its chunk met it."""
    if not 1 <= chunks <= len(y):
        raise ValueError(f"chunks must be in [1, {len(y)}], got {chunks}")
    loss = torch.zeros(())
    for c in range(chunks):
        o, a, t = obs[c::chunks], action[c::chunks], y[c::chunks]
        acts = body_activations(net, o)
        q = torch.mm(acts[-1], net.head.weight.T)
        rows = torch.arange(len(a))
        if target_q is not None:
            vec = target_q[c::chunks].clone()
            vec[rows, a] = t
            err = q - vec
            dq = 2.0 * err
        else:
            err = q[rows, a] - t
            dq = torch.zeros_like(q)
            dq[rows, a] = 2.0 * err
        loss += torch.sum(err * err)
        mean_field_step(optimizer, per_sample_moments(net, acts, dq), len(a))
    return loss / len(y)


def sequential_per_sample_step(
    net: QNetwork,
    optimizer: torch.optim.Optimizer,
    obs: torch.Tensor,
    sample_loss,
) -> None:
    """The authors' loop, for checks only: one optimiser step per row of ``obs``, in row
    order, on ``sample_loss(q_row, i)`` (a scalar from the row's 147 Q-values)."""
    for i in range(len(obs)):
        optimizer.zero_grad(set_to_none=True)
        sample_loss(net(obs[i : i + 1])[0], i).backward()
        optimizer.step()


def stand_in_fidelity(
    net: QNetwork,
    obs: torch.Tensor,
    action: torch.Tensor,
    y: torch.Tensor,
    lr: float,
    chunks: int,
    rho: float = 0.9,
    eps: float = 1e-7,
    warm: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None,
) -> dict[str, dict[str, float]]:
    """How stand-ins of the authors' n = len(obs) per-sample steps (eq 2's squared TD error
    of the taken action, Keras's RMSProp) move the weights, against the loop itself.

    All start from ``net``; the loop's mean square is first warmed by its loop over one
    earlier minibatch ``warm`` = (obs, action, y) at lr = 0, the large step's by that
    minibatch's mean gradient. Returns, per stand-in (``chunks``: :func:`per_sample_update`
    in ``chunks`` chunks; ``one_chunk``: in one; ``lr_x_n``: one step of n x lr on the
    minibatch mean, the stand-in first tried), the cosine of its weight change with the
    loop's and the ratio of their lengths.
    """
    n = len(obs)

    def flat_change(after: QNetwork) -> torch.Tensor:
        pairs = zip(after.parameters(), net.parameters(), strict=True)
        return torch.cat([(a - b).detach().reshape(-1) for a, b in pairs])

    loop = copy.deepcopy(net)
    opt = torch.optim.RMSprop(loop.parameters(), lr=0.0, alpha=rho, eps=eps)
    if warm is not None:
        wo, wa, wy = warm
        sequential_per_sample_step(loop, opt, wo, lambda q, i: (q[wa[i]] - wy[i]) ** 2)
    opt.param_groups[0]["lr"] = lr
    sequential_per_sample_step(loop, opt, obs, lambda q, i: (q[action[i]] - y[i]) ** 2)

    changes = {}
    for name, m in (("chunks", chunks), ("one_chunk", 1)):
        model = copy.deepcopy(net)
        step_opt = torch.optim.RMSprop(model.parameters(), lr=lr, alpha=rho, eps=eps)
        per_sample_update(model, step_opt, obs, action, y, m)
        changes[name] = flat_change(model)

    big = copy.deepcopy(net)
    big_opt = torch.optim.RMSprop(big.parameters(), lr=0.0, alpha=rho, eps=eps)
    for batch, rate in ((warm, 0.0), ((obs, action, y), n * lr)):
        if batch is None:
            continue
        o, a, t = batch
        big_opt.param_groups[0]["lr"] = rate
        big_opt.zero_grad(set_to_none=True)
        torch.mean((big(o).gather(1, a[:, None]).squeeze(1) - t) ** 2).backward()
        big_opt.step()
    changes["lr_x_n"] = flat_change(big)

    ref = flat_change(loop)
    out = {
        name: {
            "cosine": float(torch.nn.functional.cosine_similarity(d, ref, dim=0)),
            "length_ratio": float(d.norm() / ref.norm()),
        }
        for name, d in changes.items()
    }
    if not all(math.isfinite(v) for r in out.values() for v in r.values()):
        raise FloatingPointError("the fidelity comparison gave a non-finite value")
    return out
