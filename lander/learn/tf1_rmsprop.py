"""TensorFlow 1's RMSProp (``tf.train.RMSPropOptimizer``), the optimiser of the authors'
public Q-network agent (strath-ace/smart-ml, ``ELM-RL/qnet_agent.py``).

It differs from torch's (and TF2/Keras's) RMSprop in two places: the mean square starts
at 1, not 0, and epsilon sits inside the square root:

    ms <- rho ms + (1 - rho) g^2,    p <- p - lr g / sqrt(ms + eps)

(no momentum, not centred; TF1's defaults rho = 0.9, eps = 1e-10). Starting at 1 makes the
first steps about lr g long instead of lr sign(g): a warm-up of ~1 / (1 - rho) steps.
"""

from __future__ import annotations

import torch


class TF1RMSprop(torch.optim.Optimizer):
    """TF1's RMSProp for torch parameters (module docstring); state ``ms`` per parameter."""

    def __init__(self, params, lr: float, alpha: float = 0.9, eps: float = 1e-10):
        if not lr > 0 or not 0 <= alpha < 1 or not eps >= 0:
            raise ValueError(f"invalid TF1RMSprop settings lr={lr}, alpha={alpha}, eps={eps}")
        super().__init__(params, {"lr": lr, "alpha": alpha, "eps": eps})

    @torch.no_grad()
    def step(self, closure=None):  # noqa: D102 - torch's signature
        if closure is not None:
            raise ValueError("TF1RMSprop takes no closure")
        for group in self.param_groups:
            for p in group["params"]:
                if p.grad is None:
                    continue
                state = self.state[p]
                if not state:
                    state["ms"] = torch.ones_like(p)
                ms = state["ms"]
                ms.mul_(group["alpha"]).addcmul_(p.grad, p.grad, value=1 - group["alpha"])
                p.addcdiv_(p.grad, ms.add(group["eps"]).sqrt_(), value=-group["lr"])
