"""Convert a gymnasium env with a FrozenLake-style model ``P`` into a [`TabularMDP`][].

Works for every env registered here and for gymnasium's toy-text envs (``FrozenLake-v1``,
``CliffWalking-v1``, ``Taxi-v4``). Terminal transitions end an episode in gymnasium, but an
MDP has no episodes, so every state entered by a ``terminated=True`` transition becomes
absorbing with zero reward: the value of reaching it is exactly what the episode would have
collected. The expected reward ``R(s, a) = Σ p·r`` is returned beside the MDP.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from torch_mapirl.errors import ArgumentError
from torch_mapirl.mdp import TabularMDP, csr

__all__ = ["to_tabular_mdp", "TabularModel"]

# Above this many S·A·S entries the model is stored sparse when ``sparse=None``.
_DENSE_LIMIT = 1_000_000


class TabularModel(NamedTuple):
    """What [`to_tabular_mdp`][] returns.

    Attributes:
        mdp: The transition model.
        reward: ``(S, A)`` expected one-step reward (float64, CPU unless moved).
        terminal: ``(S,)`` bool mask of the states made absorbing.
    """

    mdp: TabularMDP
    reward: torch.Tensor
    terminal: torch.Tensor


def to_tabular_mdp(
    env: gym.Env,
    *,
    discount: float | None = None,
    initial=None,
    features="auto",
    sparse: bool | None = None,
    dtype: torch.dtype = torch.float64,
) -> TabularModel:
    """Read an env's ``P`` model into a [`TabularMDP`][] and an expected reward.

    Args:
        env (gymnasium.Env | str): A gymnasium env (wrappers are looked through), or its id for
            ``gymnasium.make``, with Discrete observation and action spaces and a
            ``P[s][a] = [(prob, next_state, reward, terminated), ...]`` model.
        discount: γ; the env's own model discount when it has one, else 0.99.
        initial (Tensor | None): Start distribution; defaults to the env's ``initial_state_distrib``.
        features (Tensor | None): Reward features Φ for [`LinearReward`][torch_mapirl.LinearReward]:

            * ``"auto"`` (default): the env's own model's state features if it has them
              (this library's envs), else ``"one_hot"``;
            * ``"one_hot"``: one indicator per state (``Φ = I``, d = S, stored sparse): a
              linear reward is then one free reward per state, as ``TabularReward`` gives;
            * an ``(S, K)`` state-feature or ``(S, A, K)`` state-action-feature tensor of your
              own (e.g. a FrozenLake "hole" and "goal" indicator, K = 2);
            * ``None``: no features (``TabularReward`` only).
        sparse: Store transitions sparse; chosen by size when ``None``.
        dtype: float32 or float64.

    Returns:
        A [`TabularModel`][] ``(mdp, reward, terminal)``.

    Raises:
        ArgumentError: The env has no ``P``, its spaces are not Discrete, or an entry of ``P``
            is not a 4-tuple, has a next state out of range or a non-finite value (named).
        MDPValidationError: The model's probabilities are invalid (from [`TabularMDP`][]).
    """
    if isinstance(env, str):  # a gymnasium id, e.g. "CliffWalking-v1"
        env = gym.make(env)
    base = env.unwrapped
    model = getattr(base, "P", None)
    if not isinstance(model, dict):
        raise ArgumentError(
            f"env {type(base).__name__} has no FrozenLake-style transition model P; "
            "only envs with P[s][a] = [(prob, next_state, reward, terminated), ...] convert"
        )
    if not isinstance(base.observation_space, spaces.Discrete) or not isinstance(base.action_space, spaces.Discrete):
        raise ArgumentError(
            "env must have Discrete observation and action spaces; got "
            f"{base.observation_space} and {base.action_space}"
        )
    S, A = int(base.observation_space.n), int(base.action_space.n)
    own = getattr(base, "mdp", None)
    if discount is None:
        discount = own.discount if isinstance(own, TabularMDP) else 0.99
    features = _choose_features(features, own, S)
    if initial is None:
        initial = getattr(base, "initial_state_distrib", None)
        if initial is None:
            raise ArgumentError("env has no initial_state_distrib; pass initial= explicitly")
    rows, cols, probs, reward, terminal = _read_model(model, S, A)
    # Terminal states become absorbing with zero reward.
    absorbing = np.flatnonzero(terminal)
    keep = ~terminal[rows % S]
    rows = np.concatenate([rows[keep], (np.arange(A)[:, None] * S + absorbing).ravel()])
    cols = np.concatenate([cols[keep], np.tile(absorbing, A)])
    probs = np.concatenate([probs[keep], np.ones(A * absorbing.size)])
    reward[absorbing] = 0.0
    matrix = csr.csr_from_coo(torch.from_numpy(rows), torch.from_numpy(cols), torch.from_numpy(probs), (A * S, S))
    if sparse is None:
        sparse = S * A * S > _DENSE_LIMIT
    transitions = matrix if sparse else matrix.to_dense().view(A, S, S).transpose(0, 1)
    mdp = TabularMDP(transitions, discount, torch.as_tensor(np.asarray(initial, dtype=np.float64)), features)
    return TabularModel(mdp.to(dtype=dtype), torch.from_numpy(reward).to(dtype), torch.from_numpy(terminal))


def _choose_features(features, own, num_states: int):
    """Resolve the ``features`` argument (see [`to_tabular_mdp`][])."""
    if isinstance(features, str):
        if features not in ("auto", "one_hot"):
            raise ArgumentError(f"features must be 'auto', 'one_hot', a tensor or None; got {features!r}")
        if features == "auto" and isinstance(own, TabularMDP) and own.features is not None:
            if own.feature_kind == "state":
                return own.features
        index = torch.arange(num_states)
        return csr.csr_from_coo(index, index, torch.ones(num_states, dtype=torch.float64), (num_states, num_states))
    return features


def _entry(entry, s: int, a: int, index: int, S: int) -> tuple:
    """``(prob, next_state, reward, terminated)`` of one model entry, or an error naming it."""
    where = f"env.P[{s}][{a}][{index}]"
    if not isinstance(entry, (tuple, list)) or len(entry) != 4:
        raise ArgumentError(
            f"{where} = {entry!r} must be a 4-tuple (probability, next_state, reward, terminated), "
            "as gymnasium's toy-text models are"
        )
    next_state = entry[1]
    if isinstance(next_state, bool) or not isinstance(next_state, (int, np.integer)) or not 0 <= next_state < S:
        raise ArgumentError(f"{where} has next state {next_state!r}, outside the {S} states [0, {S})")
    return entry


def _read_model(model: dict, S: int, A: int):
    """Flatten ``P`` into action-major COO triplets, expected rewards and the terminal mask."""
    rows, cols, probs = [], [], []
    reward = np.zeros((S, A))
    terminal = np.zeros(S, dtype=bool)
    for s in range(S):
        if s not in model:
            raise ArgumentError(f"env.P has no entry for state {s}")
        for a in range(A):
            if a not in model[s]:
                raise ArgumentError(f"env.P[{s}] has no entry for action {a}")
            for index, entry in enumerate(model[s][a]):
                prob, next_state, r, done = _entry(entry, s, a, index, S)
                if not (math.isfinite(float(r)) and math.isfinite(float(prob))):
                    raise ArgumentError(
                        f"env.P[{s}][{a}][{index}] = (prob {prob}, next state {next_state}, reward {r}): the "
                        "probability and the reward must be finite"
                    )
                rows.append(a * S + s)
                cols.append(int(next_state))
                probs.append(float(prob))
                reward[s, a] += float(prob) * float(r)
                if done:
                    terminal[int(next_state)] = True
    return (
        np.asarray(rows, dtype=np.int64),
        np.asarray(cols, dtype=np.int64),
        np.asarray(probs, dtype=np.float64),
        reward,
        terminal,
    )
