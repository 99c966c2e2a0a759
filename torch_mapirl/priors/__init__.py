r"""Priors over reward parameters, ``nn.Module``s that are ``torch.distributions`` (Eq. 3; docs/math.md, Priors).

Each prior is i.i.d. over the coordinates of the parameter θ (the reward weights ``w`` in every
experiment of the paper; docs/math.md, Priors), optionally truncated to a box ``[low, high]`` — the
paper's ``|R| ≤ Rmax``. The box is part of the prior: outside it the log density is ``−∞`` and
[`fit_map`][torch_mapirl.fit_map] projects onto it after every step. Truncation changes only the
normalizer, so gradients inside the box are those of the untruncated density.

Hyperparameters are buffers (they move with ``.to()``) and are validated like
``torch.distributions`` arguments: ``scale`` is a standard deviation and must be positive,
``low < high`` everywhere, and everything must be finite.
"""

from torch_mapirl.priors._location_scale import GaussianPrior, LaplacePrior
from torch_mapirl.priors._priors import Prior, UniformPrior
from torch_mapirl.priors._truncated import TRUNCATION_MODES, sample_truncated_normal, truncate

__all__ = ["Prior", "UniformPrior", "GaussianPrior", "LaplacePrior"]
