r"""Projected gradient descent with Armijo backtracking: a box-aware ``torch.optim`` optimizer.

The step of docs/math.md, Algorithm 1: the region cache
(``θ ← clip(θ − t ∇loss, low, high)``) with ``t`` halved until the Armijo condition
``loss(θ_new) ≤ loss(θ) − c·∇loss·(θ − θ_new)`` holds, then grown for the next step. Unlike
L-BFGS followed by projection, every trial point is feasible and every accepted step decreases
the loss, so it stays well behaved when the prior's box is active at the MAP (uniform priors).
"""

from __future__ import annotations

import math

import torch

from torch_mapirl.errors import ArgumentError

__all__ = ["ProjectedGradient"]


class ProjectedGradient(torch.optim.Optimizer):
    """Projected gradient descent with backtracking; ``step`` needs a closure (like L-BFGS).

    Args:
        params (Iterable[Tensor]): Parameters.
        lr: Initial trial step.
        bounds (Sequence[tuple[Tensor, Tensor] | None] | None): Per-parameter ``(low, high)`` tensors (or
            ``None`` for no box), in ``params`` order.
        shrink: Backtracking factor.
        grow: Step growth after an accepted step.
        armijo: Sufficient-decrease constant c.
        max_backtracks: Trials per step before giving up (the parameters are then unchanged).
    """

    def __init__(
        self,
        params,
        lr: float = 1.0,
        *,
        bounds=None,
        shrink: float = 0.5,
        grow: float = 2.0,
        armijo: float = 1e-4,
        max_backtracks: int = 40,
    ) -> None:
        if not (math.isfinite(lr) and lr > 0):
            raise ArgumentError(f"lr must be a finite number > 0; got {lr}")
        if not 0 < shrink < 1 or grow < 1:
            raise ArgumentError("need 0 < shrink < 1 and grow >= 1")
        super().__init__(params, {"lr": lr})
        parameters = [p for group in self.param_groups for p in group["params"]]
        if bounds is not None and len(bounds) != len(parameters):
            raise ArgumentError(
                f"bounds must give one (low, high) per parameter; got {len(bounds)} for {len(parameters)}"
            )
        self.bounds = bounds
        self.shrink, self.grow, self.armijo, self.max_backtracks = shrink, grow, armijo, max_backtracks

    def _parameters(self):
        return [p for group in self.param_groups for p in group["params"]]

    @torch.no_grad()
    def _set(self, origin, gradients, step):
        for index, (p, x, g) in enumerate(zip(self._parameters(), origin, gradients, strict=True)):
            candidate = x - step * g
            if self.bounds is not None and self.bounds[index] is not None:
                low, high = self.bounds[index]
                candidate = torch.maximum(low, torch.minimum(high, candidate))
            p.copy_(candidate)

    def step(self, closure):
        """Take one projected step with Armijo backtracking.

        Args:
            closure (Callable[[], Tensor]): Re-evaluates the loss with gradients (as for L-BFGS).

        Returns:
            (float): The loss after the accepted step, or the starting loss when no trial step was
                accepted within ``max_backtracks`` (the parameters are then unchanged).

        Raises:
            ArgumentError: ``closure`` is ``None``.
        """
        if closure is None:
            raise ArgumentError("ProjectedGradient.step needs a closure that returns the loss")
        with torch.enable_grad():
            loss = float(closure())
        parameters = self._parameters()
        origin = [p.detach().clone() for p in parameters]
        gradients = [torch.zeros_like(p) if p.grad is None else p.grad.detach().clone() for p in parameters]
        state = self.state[parameters[0]]
        trial = state.get("step", self.param_groups[0]["lr"])
        for _ in range(self.max_backtracks):
            self._set(origin, gradients, trial)
            decrease = sum(
                float((g * (x - p.detach())).sum()) for p, x, g in zip(parameters, origin, gradients, strict=True)
            )
            with torch.enable_grad():
                new = float(closure())
            if math.isfinite(new) and new <= loss - self.armijo * decrease:
                state["step"] = trial * self.grow
                return new
            trial *= self.shrink
        with torch.no_grad():
            for p, x in zip(parameters, origin, strict=True):
                p.copy_(x)
        state["step"] = trial
        return loss


LBFGS_DEFAULTS = {"lr": 1.0, "max_iter": 1, "max_eval": 25, "history_size": 20, "line_search_fn": "strong_wolfe"}
"""The L-BFGS settings of every fit: one iteration per ``fit_map`` step, a strong-Wolfe line search,
20 curvature pairs. ``max_eval`` is explicit because torch derives it from ``max_iter``
(1.25·max_iter), which for one iteration per step would leave the line search one evaluation."""


class BoundedLBFGS(torch.optim.Optimizer):
    """L-BFGS while the box is inactive, projected gradient from the first step that leaves it.

    L-BFGS followed by projection is not a valid box-constrained method: its line search probes
    outside the box and clipping invalidates its curvature pairs, which drove uniform-prior MAP
    fits to the box corners (MAP-B-U on 24²/36: ‖w*−w^L‖ 5.75, V gap 11.5 over 3 sets). Gaussian-
    prior MAPs lie well inside the box, where L-BFGS is much faster than a first-order method.
    This optimizer therefore runs L-BFGS (strong Wolfe, one iteration per step) until a step ends
    outside the box, then switches for good to `ProjectedGradient`.

    Args:
        params (Iterable[Tensor]): Parameters.
        bounds (Sequence[tuple[Tensor, Tensor]]): Per-parameter ``(low, high)`` tensors, in ``params`` order.
        history_size: L-BFGS memory.
    """

    def __init__(self, params, bounds, *, history_size: int = LBFGS_DEFAULTS["history_size"]) -> None:
        super().__init__(params, {})
        parameters = [p for group in self.param_groups for p in group["params"]]
        self.bounds = bounds
        self.lbfgs = torch.optim.LBFGS(parameters, **{**LBFGS_DEFAULTS, "history_size": history_size})
        self.projected = ProjectedGradient(parameters, lr=1.0, bounds=bounds)
        self.switched = False

    def _outside(self) -> bool:
        parameters = [p for group in self.param_groups for p in group["params"]]
        return any(bool(((p < low) | (p > high)).any()) for p, (low, high) in zip(parameters, self.bounds, strict=True))

    def step(self, closure):
        """One L-BFGS step, or one projected-gradient step once a step has left the box.

        Args:
            closure (Callable[[], Tensor]): Re-evaluates the loss with gradients.

        Returns:
            (float | Tensor): The loss the inner optimizer returned.
        """
        if self.switched:
            return self.projected.step(closure)
        loss = self.lbfgs.step(closure)
        if self._outside():
            self.switched = True
        return loss

    def state_dict(self) -> dict:
        """Which phase it is in and both inner optimizers' states (what a ``fit_map`` checkpoint stores)."""
        return {"switched": self.switched, "lbfgs": self.lbfgs.state_dict(), "projected": self.projected.state_dict()}

    def load_state_dict(self, state_dict: dict) -> None:
        """Restore a [`state_dict`][torch_mapirl.fitting.BoundedLBFGS.state_dict].

        Args:
            state_dict: What ``state_dict()`` returned.
        """
        self.switched = bool(state_dict["switched"])
        self.lbfgs.load_state_dict(state_dict["lbfgs"])
        self.projected.load_state_dict(state_dict["projected"])
