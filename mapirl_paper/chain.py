r"""Figure 1: the posterior over ``(R(s1), R(s5))`` on the 5-state chain.

The setting is in docs/math.md, The five-state chain of Figure 1.
The chain's reward is ``r = (r1, 0, 0, 0, r5)`` with ``(r1, r5) ∈ [0, 1]²`` and the data are one
optimal action (a1) per state. For each prior the posterior is evaluated on a grid; its MAP
(by [`fit_map`][torch_mapirl.fit_map] and by the grid), its mean (by quadrature) and the optimal
policies of both are compared with the paper's claim: the MAP lies in the true policy's
optimality region, the posterior mean does not.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from mapirl_paper.problems import build_posterior, make_problem
from torch_mapirl.fitting import fit_map
from torch_mapirl.metrics import optimal_policy

__all__ = ["ChainFigure", "chain_figure", "region_boundary_slope", "DEFAULT_BETA"]

#: The paper's claims hold for β ≈ 1.05–1.15 under our reading (docs/math.md, The five-state chain of Figure 1).
DEFAULT_BETA = 1.1


@dataclass
class ChainFigure:
    """Everything Figure 1 shows, for one prior."""

    prior: str
    grid: torch.Tensor  # (n,) coordinates on each axis
    log_posterior: torch.Tensor  # (n, n) indexed [i(r1), j(r5)], normalized so exp sums to 1 with the weights
    map_fit: list[float]
    map_grid: list[float]
    posterior_mean: list[float]
    map_policy: list[int]
    mean_policy: list[int]
    fit_steps: int


def region_boundary_slope(beta_free_mdp=None, *, iterations: int = 60) -> float:
    """The slope k of the a1-everywhere region's binding boundary ``r5 = k·r1`` (k = 3.8815).

    See docs/math.md, The optimality region test.

    Found by bisection on "the optimal policy is a1 everywhere" along ``r1 = 1``.
    """
    problem = make_problem("chain")
    mdp = problem.mdp if beta_free_mdp is None else beta_free_mdp
    low, high = 0.0, 100.0
    for _ in range(iterations):
        middle = 0.5 * (low + high)
        policy = optimal_policy(mdp, mdp.linear_reward(torch.tensor([1.0, middle], dtype=torch.float64)))
        if bool((policy == 0).all()):
            high = middle
        else:
            low = middle
    return 0.5 * (low + high)


def chain_figure(prior: str, *, beta: float = DEFAULT_BETA, points: int = 101) -> ChainFigure:
    """Posterior grid, MAP (fit and grid), posterior mean and their policies for one prior."""
    problem = make_problem("chain")
    posterior = build_posterior(problem, "boltzmann", prior, beta=beta)
    grid = torch.linspace(0.0, 1.0, points, dtype=torch.float64)
    r1, r5 = torch.meshgrid(grid, grid, indexing="ij")
    weights = torch.stack([r1.reshape(-1), r5.reshape(-1)], dim=-1)
    with torch.no_grad():
        rewards = problem.mdp.linear_reward(weights)
        log_likelihood = posterior.likelihood(rewards)
        log_prior = torch.stack([posterior.prior(w) for w in weights])
    log_joint = (log_likelihood + log_prior).reshape(points, points)
    # trapezoid quadrature on [0, 1]²
    edge = torch.ones(points, dtype=torch.float64)
    edge[0] = edge[-1] = 0.5
    quadrature = (edge[:, None] * edge[None, :]) / (points - 1) ** 2
    log_weights = log_joint + quadrature.log()
    normalized = log_weights - torch.logsumexp(log_weights.reshape(-1), 0)
    probability = normalized.exp()
    mean = [float((probability * r1).sum()), float((probability * r5).sum())]
    best = int(log_joint.reshape(-1).argmax())
    map_grid = [float(weights[best, 0]), float(weights[best, 1])]

    with torch.no_grad():
        posterior.reward_model.weight.copy_(torch.tensor([0.5, 0.5]))
    result = fit_map(posterior, max_steps=200)
    map_fit = result.weight.tolist()

    def policy(weight: list[float]) -> list[int]:
        return optimal_policy(problem.mdp, problem.mdp.linear_reward(torch.tensor(weight))).tolist()

    return ChainFigure(prior, grid, normalized, map_fit, map_grid, mean, policy(map_fit), policy(mean), result.steps)


def plot_chain_figures(figures: list[ChainFigure], slope: float, path: str) -> None:
    """Save Figure 1 (one panel per prior) as a PNG; needs the ``plot`` extra (matplotlib)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(figures), figsize=(5.2 * len(figures), 4.6), squeeze=False)
    for axis, figure in zip(axes[0], figures, strict=True):
        grid = figure.grid.numpy()
        image = axis.contourf(grid, grid, figure.log_posterior.exp().T.numpy(), levels=30, cmap="viridis")
        fig.colorbar(image, ax=axis, label="posterior probability per grid cell")
        line = torch.linspace(0, 1 / slope, 50)
        axis.plot(line, slope * line, "k-", lw=1.5, label=f"region boundary r5 = {slope:.4f}·r1")
        axis.plot(*figure.map_fit, "r*", ms=14, label="MAP (fit_map)", clip_on=False, zorder=5)
        axis.plot(*figure.map_grid, "wx", ms=9, mew=2, label="MAP (grid)", clip_on=False, zorder=5)
        axis.plot(*figure.posterior_mean, "o", color="orange", ms=9, label="posterior mean", clip_on=False, zorder=5)
        axis.plot(0.1, 1.0, "s", color="white", mfc="none", ms=9, label="true reward", clip_on=False, zorder=5)
        axis.set_xlim(0, 1)
        axis.set_ylim(0, 1)
        axis.set_xlabel("R(s1)")
        axis.set_ylabel("R(s5)")
        axis.set_title(f"{figure.prior} prior")
        axis.legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
