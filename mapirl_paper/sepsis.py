r"""A clinical MDP: ICU-Sepsis (Choudhary, Gupta & Thomas 2024), logged decisions and what they imply.

ICU-Sepsis is a tabular MDP built from MIMIC-III sepsis patients: 713 patient states (clusters of
47 measurements), death (713), survival (714) and an absorbing end state (715); 25 actions, five
levels of IV fluids × five of vasopressors (action = 5·fluids + vasopressors, 0 = neither), and
the clinicians' empirical policy. Here logged decisions are simulated from that clinician policy
(from the MDP's start distribution, ending on death or survival), and two models read them:

* **MAP-BIRL**: the Boltzmann likelihood with a Gaussian prior, its Laplace posterior, and from
  its draws the posterior probability that each action is optimal in each state;
* **the soft-choice fit**: maximum likelihood of the dynamic logit model with standard errors.

The reward is linear in four features: the outcome (+1 survival, −1 death), the patient state's
SOFA score (standardized, as a cost), and the fluid and vasopressor levels given (0–4, as costs;
only in patient states): what the clinicians trade against each other. The episodic benchmark
has γ = 1; a stationary model needs γ < 1, so γ = 0.99.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor, nn

import torch_mapirl as mi
from mapirl_paper.provenance import check_sha256

__all__ = [
    "SEPSIS_SHA256",
    "DEATH",
    "SURVIVAL",
    "END",
    "SepsisProblem",
    "load_sepsis",
    "feature_names",
    "SoftOutcomeReward",
    "optimal_action_probabilities",
]

#: SHA-256 of ``data/icu_sepsis/icu_sepsis_mdp.npz`` as committed.
SEPSIS_SHA256 = "31083b0214a8434fb4f75090587844d250885394651d76f73d5110bba3a4d240"
NUM_STATES, NUM_ACTIONS = 716, 25
DEATH, SURVIVAL, END = 713, 714, 715
DISCOUNT = 0.99


@dataclass(frozen=True)
class SepsisProblem:
    """The MDP with features and what the file says about its states.

    Attributes:
        mdp: 716 states, 25 actions, γ = 0.99, sparse transitions, the four features.
        clinician_policy: ``(716, 25)`` the clinicians' action frequencies (uniform at the three end states).
        sofa: ``(716,)`` the states' mean SOFA scores.
        terminal: ``(716,)`` bool, the end states (death, survival, absorbing).
    """

    mdp: mi.TabularMDP
    clinician_policy: Tensor
    sofa: Tensor
    terminal: Tensor


def feature_names() -> tuple[str, ...]:
    """The four feature names, in the order of the weight."""
    return ("outcome", "SOFA cost", "fluids cost", "vasopressor cost")


def load_sepsis(path: str) -> SepsisProblem:
    """The ICU-Sepsis MDP from the committed file, after checking its checksum.

    Args:
        path: ``data/icu_sepsis/icu_sepsis_mdp.npz``.

    Returns:
        The [`SepsisProblem`][].

    Raises:
        FileFormatError: The file's SHA-256 is not the committed one's.
    """
    check_sha256(path, SEPSIS_SHA256, "ICU-Sepsis MDP")
    data = np.load(path)
    S, A = NUM_STATES, NUM_ACTIONS
    index = torch.from_numpy(np.stack([data["state"], data["action"], data["next_state"]]).astype(np.int64))
    probability = torch.from_numpy(data["probability"])
    transitions = torch.sparse_coo_tensor(index, probability, (S, A, S), check_invariants=True).coalesce()
    sofa = torch.from_numpy(data["sofa"])
    mdp = mi.TabularMDP(transitions, DISCOUNT, initial=torch.from_numpy(data["initial"]), features=_features(sofa))
    policy = torch.from_numpy(data["clinician_policy"]).clone()
    terminal = torch.zeros(S, dtype=torch.bool)
    terminal[DEATH:] = True
    policy[terminal] = 1.0 / A  # no decision is taken there: the logged trajectories stop on entering
    return SepsisProblem(mdp, policy / policy.sum(-1, keepdim=True), sofa, terminal)


def _features(sofa: Tensor) -> Tensor:
    S, A = NUM_STATES, NUM_ACTIONS
    features = torch.zeros(S, A, 4, dtype=torch.float64)
    features[SURVIVAL, :, 0], features[DEATH, :, 0] = 1.0, -1.0
    patients = sofa[:DEATH]
    features[:DEATH, :, 1] = -((patients - patients.mean()) / patients.std())[:, None]
    levels = torch.arange(A, dtype=torch.float64)
    features[:DEATH, :, 2] = -(levels // 5)  # the fluid level's cost
    features[:DEATH, :, 3] = -(levels % 5)  # the vasopressor level's cost
    return features


class SoftOutcomeReward(nn.Module):
    r"""``R = Φw`` plus ``−τ log A`` at the three end states, for the soft-choice model.

    No decision is taken at death, survival or the absorbing state, but the soft values would
    credit them with the entropy ``τ log A`` of a free choice among A equal actions every step,
    ``τ log A / (1 − γ)`` in all — more than any patient state's. The offset cancels it, so that
    ending the stay is worth only its outcome.

    Args:
        mdp: The sepsis MDP (its features).
        temperature: τ of the soft-choice likelihood.
    """

    def __init__(self, mdp: mi.TabularMDP, temperature: float = 1.0) -> None:
        super().__init__()
        self.linear = mi.LinearReward(mdp)
        offset = torch.zeros(mdp.num_states, mdp.num_actions, dtype=torch.float64)
        offset[DEATH:] = -temperature * float(np.log(mdp.num_actions))
        self.register_buffer("offset", offset)

    def forward(self) -> Tensor:
        """The reward ``(S, A)``."""
        return self.linear() + self.offset


def optimal_action_probabilities(mdp: mi.TabularMDP, draws: Tensor, batch: int = 50) -> Tensor:
    """``P(a is optimal | s)`` over posterior draws of the weight: ``(S, A)`` frequencies.

    Args:
        mdp: The MDP.
        draws: ``(n, K)`` weights.
        batch: Draws solved at once.

    Returns:
        ``(S, A)``: the share of draws whose optimal policy takes ``a`` in ``s`` (ties to the lowest index).
    """
    counts = torch.zeros(mdp.num_states, mdp.num_actions, dtype=torch.float64)
    for start in range(0, draws.shape[0], batch):
        policies = mi.mdp.policy_iteration(mdp, mdp.linear_reward(draws[start : start + batch])).policy
        counts.scatter_add_(1, policies.T, torch.ones_like(policies.T, dtype=torch.float64))
    return counts / draws.shape[0]


def timed(function, *args, **kwargs):
    """``(function(*args, **kwargs), seconds)``."""
    started = time.perf_counter()
    value = function(*args, **kwargs)
    return value, time.perf_counter() - started
