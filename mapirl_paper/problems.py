r"""The paper's problems and MAP configurations (docs/math.md, Experiment settings), built the same way everywhere.

A *problem* is a domain, a true reward and the expert's demonstrations drawn from one seed: for
the gridworld a fresh ``w* ∼ N(0, 0.1²)`` truncated to ``|w| ≤ 1`` and 10 trajectories of 50
steps from the expert's optimal policy with ``s₁ ∼ α`` (one generator per seed as in the authors'
harness; docs/math.md, The gridworld of Table 2); for the chain the true ``(r1, r5) = (0.1, 1)``
and one optimal action per state (docs/math.md, The five-state chain of Figure 1). A
*configuration* is ``MAP-<likelihood>-<prior>``, e.g. ``MAP-B-G``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from torch_mapirl import LinearReward, LogPosterior
from torch_mapirl.data import Demonstrations
from torch_mapirl.envs import (
    FAST_EXPERT,
    SLOW_EXPERT,
    chain_mdp,
    gridworld_mdp,
    racetrack_mdp,
    sample_episodes,
    sample_gridworld_weights,
)
from torch_mapirl.errors import ArgumentError
from torch_mapirl.likelihoods import (
    BoltzmannLikelihood,
    GameLikelihood,
    MaxEntLikelihood,
    PolicyMatchingLikelihood,
    ValueLikelihood,
)
from torch_mapirl.mdp import TabularMDP, policy_iteration
from torch_mapirl.priors import GaussianPrior, LaplacePrior, Prior, UniformPrior

__all__ = ["Problem", "make_problem", "make_prior", "build_posterior", "algorithm_name", "ALGORITHM_LETTERS"]

#: Letters of the paper's algorithm names: likelihood (B, E, J, V; W for the MWAL game value,
#: whose "G" would clash with the Gaussian prior) and prior (G, U, L).
ALGORITHM_LETTERS = {
    "likelihood": {"boltzmann": "B", "maxent": "E", "policy_matching": "J", "value": "V", "game": "W"},
    "prior": {"gaussian": "G", "uniform": "U", "laplace": "L"},
}

LIKELIHOODS = {
    "boltzmann": BoltzmannLikelihood,
    "maxent": MaxEntLikelihood,
    "policy_matching": PolicyMatchingLikelihood,
    "value": ValueLikelihood,
    "game": GameLikelihood,
}


@dataclass
class Problem:
    """A domain with its true reward and demonstrations.

    Attributes:
        env: ``"chain"`` or ``"gridworld"``.
        name: Run-directory name of the domain, e.g. ``gridworld24x24-d36``.
        mdp: The MDP (with features).
        true_weight: ``w*``.
        true_reward: ``Φ w*``.
        demonstrations: The expert data.
        seed: The seed everything was drawn from.
        generator: The generator after drawing (for the initial point of a fit).
    """

    env: str
    name: str
    mdp: TabularMDP
    true_weight: torch.Tensor
    true_reward: torch.Tensor
    demonstrations: Demonstrations
    seed: int
    generator: torch.Generator


#: The racetrack's experts (docs/math.md, The racetrack of Tables 3 and 4).
RACETRACK_EXPERTS = {"slow": SLOW_EXPERT, "fast": FAST_EXPERT}
#: The racetrack prior's box: the paper states none; PolicyWalk's lattice needs one (Rmax = 2).
RACETRACK_BOX = 2.0


def make_problem(
    env: str = "gridworld",
    *,
    size: int = 24,
    block: int = 4,
    seed: int = 0,
    trajectories: int | None = None,
    horizon: int | None = None,
    weight_std: float = 0.1,
    expert: str = "fast",
) -> Problem:
    """Build the chain, a gridworld or a racetrack problem from one seed (docs/math.md, Experiment settings).

    Args:
        env: ``"chain"``, ``"gridworld"`` or ``"racetrack"``.
        size: Gridworld side N.
        block: Gridworld feature block side M.
        seed: Seed of the true weight (gridworld) and of the demonstrations.
        trajectories: Demonstrations per set (default 10 for the gridworld, 5 for the racetrack).
        horizon: Trajectory length (gridworld, default 50) or cap (racetrack, default 100:
            episodes run start to goal).
        weight_std: Std of the gridworld's true weights.
        expert: Racetrack expert, ``"slow"`` or ``"fast"``.
    """
    generator = torch.Generator().manual_seed(seed)
    if env == "racetrack":
        if expert not in RACETRACK_EXPERTS:
            raise ArgumentError(f"expert must be one of {sorted(RACETRACK_EXPERTS)}; got {expert!r}")
        mdp = racetrack_mdp()
        weight = torch.tensor(RACETRACK_EXPERTS[expert], dtype=torch.float64)
        reward = mdp.linear_reward(weight)
        policy = policy_iteration(mdp, reward).policy
        states, actions = sample_episodes(mdp, policy, trajectories or 5, generator, max_steps=horizon or 100)
        return Problem(
            "racetrack", f"racetrack-{expert}", mdp, weight, reward, Demonstrations(states, actions), seed, generator
        )
    trajectories, horizon = trajectories or 10, horizon or 50
    if env == "chain":
        mdp = chain_mdp()
        weight = torch.tensor([0.1, 1.0], dtype=torch.float64)
        demos = Demonstrations([[s] for s in range(mdp.num_states)], [[0]] * mdp.num_states)
        return Problem("chain", "chain", mdp, weight, mdp.linear_reward(weight), demos, seed, generator)
    if env != "gridworld":
        raise ArgumentError(f"env must be 'chain', 'gridworld' or 'racetrack'; got {env!r}")
    mdp = gridworld_mdp(size, block)
    weight = sample_gridworld_weights(mdp.num_features, generator, std=weight_std)
    reward = mdp.linear_reward(weight)
    expert_policy = policy_iteration(mdp, reward).policy
    demos = Demonstrations.sample(mdp, expert_policy, trajectories, horizon, generator)
    name = f"gridworld{size}x{size}-d{mdp.num_features}"
    return Problem("gridworld", name, mdp, weight, reward, demos, seed, generator)


def _prior_setting(env: str) -> tuple[torch.Tensor | float, float, float, float]:
    """``(loc, default std, low, high)`` of the priors of a domain (gridworld for unknown names)."""
    if env == "racetrack":
        return torch.tensor([1.0, 0.0, 0.0, 0.0, 0.0]), 1.0, -RACETRACK_BOX, RACETRACK_BOX
    if env == "chain":
        return torch.tensor([0.1, 1.0]), 1.0, 0.0, 1.0
    return 0.0, 0.1, -1.0, 1.0


def make_prior(problem: Problem, prior: str, *, std: float | None = None) -> Prior:
    """The prior of a configuration: the "true" one of each domain for ``gaussian``.

    gridworld: ``N(0, 0.1²)``, ``Laplace(0, 0.1)`` or uniform, all on ``[−1, 1]^d``;
    chain: ``N((0.1, 1), 1)`` or uniform on ``[0, 1]²`` (docs/math.md, The five-state chain of Figure 1);
    racetrack: ``N(1, 1)`` on the goal weight and ``N(0, 1)`` on the rest, or uniform, on
    ``[−2, 2]^5`` (docs/math.md, The racetrack of Tables 3 and 4).
    """
    loc, default_std, low, high = _prior_setting(problem.env)
    scale = default_std if std is None else std
    if prior == "gaussian":
        return GaussianPrior(loc, scale, low, high)
    if prior == "uniform":
        return UniformPrior(low, high)
    if prior == "laplace":
        return LaplacePrior(loc, scale, low, high)
    raise ArgumentError(f"prior must be one of {sorted(ALGORITHM_LETTERS['prior'])}; got {prior!r}")


def algorithm_name(likelihood: str, prior: str) -> str:
    """``MAP-<likelihood letter>-<prior letter>``, e.g. ``MAP-B-G``."""
    try:
        return f"MAP-{ALGORITHM_LETTERS['likelihood'][likelihood]}-{ALGORITHM_LETTERS['prior'][prior]}"
    except KeyError as error:
        raise ArgumentError(f"unknown likelihood or prior: {error}") from error


def build_posterior(
    problem: Problem,
    likelihood: str = "boltzmann",
    prior: str = "gaussian",
    *,
    beta: float = 1.0,
    cache: str = "cached",
    **likelihood_options,
) -> LogPosterior:
    """The log posterior of a configuration, started at a draw from its prior (Algorithm 1, step 1)."""
    if likelihood not in LIKELIHOODS:
        raise ArgumentError(f"likelihood must be one of {sorted(LIKELIHOODS)}; got {likelihood!r}")
    prior_module = make_prior(problem, prior)
    start = prior_module.sample((problem.mdp.num_features,), problem.generator)
    options = dict(likelihood_options)
    # the paper's hyperparameters (β of f_E, f_J, f_V, f_G) were tuned per trajectory; f_B sums
    options.setdefault("aggregate", "sum" if likelihood == "boltzmann" else "mean")
    if LIKELIHOODS[likelihood].uses_optimal_q:
        options["cache_mode"] = cache
    made = LIKELIHOODS[likelihood](problem.mdp, problem.demonstrations, beta=beta, **options)
    return LogPosterior(LinearReward(problem.mdp, start), prior_module, made)
