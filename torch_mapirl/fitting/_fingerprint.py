r"""Fingerprints of everything that defines a fit, so that a checkpoint resumes only its own.

A checkpoint holds a reward model's and an optimizer's state. Loaded into another problem
with the same parameter shapes — other data, another β, another prior — it would be accepted
and, had it converged, returned as that problem's answer. [`fit_fingerprint`][] therefore
describes each part of a fit by a short readable summary and a SHA-256 digest of its contents:

* ``mdp``: sizes, γ, the transition matrix, the start distribution and the features;
* ``demonstrations``: every state, action and trajectory length;
* ``prior``: its class, box and hyperparameters;
* ``likelihood``: its class and every hyperparameter (β, the slack power, the horizon, …);
* ``reward_model``: its class, structure (``repr``) and the names and shapes of its parameters
  and buffers — not their values, which the fit changes;
* ``optimizer``: its class and the settings of every parameter group.

[`check_fingerprint`][] names each part that differs, with both summaries.
"""

from __future__ import annotations

import hashlib
import numbers

import torch
from torch import Tensor, nn

from torch_mapirl.errors import ArgumentError

__all__ = ["fit_fingerprint", "check_fingerprint", "FINGERPRINT_PARTS"]

#: The parts of a fit a fingerprint covers, in the order they are reported.
FINGERPRINT_PARTS = ("mdp", "demonstrations", "prior", "likelihood", "reward_model", "optimizer")


def fit_fingerprint(posterior, optimizer: torch.optim.Optimizer) -> dict[str, dict[str, str]]:
    """``{part: {"summary": ..., "digest": ...}}`` for every part of the fit.

    Args:
        posterior (LogPosterior): The [`LogPosterior`][torch_mapirl.LogPosterior] being fitted.
        optimizer: Its optimizer.

    Returns:
        One entry per name in `FINGERPRINT_PARTS`.
    """
    likelihood = posterior.likelihood
    mdp, demonstrations = likelihood.mdp, likelihood.demonstrations
    parts = {
        "mdp": (
            f"TabularMDP(S={mdp.num_states}, A={mdp.num_actions}, discount={mdp.discount}, "
            f"features={mdp.num_features})",
            [mdp.num_states, mdp.num_actions, mdp.discount, mdp.transition_matrix, mdp.initial, mdp.features],
        ),
        "demonstrations": (
            f"{len(demonstrations)} trajectories, {int(demonstrations.lengths.sum())} steps",
            [demonstrations.states, demonstrations.actions, demonstrations.lengths],
        ),
        "prior": _module_part(posterior.prior),
        "likelihood": _module_part(likelihood, with_tensors=False),
        "reward_model": _structure_part(posterior.reward_model),
        "optimizer": _optimizer_part(optimizer),
    }
    return {name: {"summary": summary, "digest": _digest(items)} for name, (summary, items) in parts.items()}


def check_fingerprint(saved, current: dict[str, dict[str, str]], path) -> None:
    """Raise unless ``saved`` (from a checkpoint) matches ``current`` in every part.

    Args:
        saved (dict): The checkpoint's fingerprint.
        current: [`fit_fingerprint`][] of the fit being resumed.
        path (str | os.PathLike): The checkpoint, for the message.

    Raises:
        ArgumentError: A part differs (each one is named with its saved and current summary),
            or the saved fingerprint is malformed.
    """
    if not isinstance(saved, dict) or set(saved) != set(FINGERPRINT_PARTS):
        raise ArgumentError(f"checkpoint {path} has a malformed fingerprint (parts {sorted(saved or ())})")
    differing = [name for name in FINGERPRINT_PARTS if saved[name].get("digest") != current[name]["digest"]]
    if differing:
        lines = [
            f"  {name}: checkpoint {saved[name].get('summary')!s}; this fit {current[name]['summary']}"
            for name in differing
        ]
        raise ArgumentError(
            f"checkpoint {path} was written by a different fit ({', '.join(differing)} differ"
            f"{'s' if len(differing) == 1 else ''}); delete it or pass another checkpoint path:\n" + "\n".join(lines)
        )


def _module_part(module: nn.Module | None, *, with_tensors: bool = True) -> tuple[str, list]:
    """Class, scalar hyperparameters and (optionally) tensor state of a prior or likelihood."""
    if module is None:
        return "none (flat)", ["none"]
    settings = {
        key: value
        for key, value in sorted(vars(module).items())
        if not key.startswith("_") and key != "training" and _is_setting(value)
    }
    summary = f"{type(module).__name__}({', '.join(f'{k}={v!r}' for k, v in settings.items())})"
    items: list = [type(module).__qualname__, repr(settings)]
    if with_tensors:
        items += [f"{name}:" for name in module.state_dict()] + list(module.state_dict().values())
    return summary, items


def _structure_part(model: nn.Module) -> tuple[str, list]:
    """Class, ``repr`` and parameter/buffer names and shapes of the reward model."""
    shapes = [(name, tuple(p.shape), p.requires_grad) for name, p in model.named_parameters()]
    buffers = [(name, tuple(b.shape)) for name, b in model.named_buffers()]
    summary = f"{type(model).__name__} with parameters {[(n, s) for n, s, _ in shapes]}"
    return summary, [type(model).__qualname__, repr(model), repr(shapes), repr(buffers)]


def _optimizer_part(optimizer: torch.optim.Optimizer) -> tuple[str, list]:
    """Class and per-group settings (every key but ``params``) of the optimizer."""
    groups = [
        {key: _plain(value) for key, value in sorted(group.items()) if key != "params"}
        for group in optimizer.param_groups
    ]
    sizes = [[tuple(p.shape) for p in group["params"]] for group in optimizer.param_groups]
    summary = f"{type(optimizer).__name__}({', '.join(f'{k}={v!r}' for k, v in groups[0].items())})"
    return summary, [type(optimizer).__qualname__, repr(groups), repr(sizes)]


def _is_setting(value) -> bool:
    return value is None or isinstance(value, (bool, numbers.Number, str, tuple))


def _plain(value):
    """A hyperparameter in a form whose ``repr`` is stable (tensors become lists)."""
    if isinstance(value, Tensor):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return type(value)(_plain(v) for v in value)
    return value


def _digest(items: list) -> str:
    """SHA-256 over a list of scalars, strings, ``None`` and tensors (dense, CSR or COO)."""
    hasher = hashlib.sha256()
    for item in items:
        if isinstance(item, Tensor):
            for piece in _tensor_pieces(item):
                piece = piece.detach().cpu().contiguous()
                hasher.update(f"{piece.dtype}{tuple(piece.shape)}".encode())
                hasher.update(piece.reshape(-1).view(torch.uint8).numpy().tobytes())
        else:
            hasher.update(repr(item).encode())
        hasher.update(b"|")
    return hasher.hexdigest()


def _tensor_pieces(tensor: Tensor) -> list[Tensor]:
    if tensor.layout == torch.sparse_csr:
        return [tensor.crow_indices(), tensor.col_indices(), tensor.values()]
    if tensor.layout == torch.sparse_coo:
        tensor = tensor.coalesce()
        return [tensor.indices(), tensor.values()]
    return [tensor]
