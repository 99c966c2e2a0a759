r"""The Q* core: differentiable optimal action values with the reward-optimality-region cache.

Start here. Everything the library infers goes through one map, the reward ``R`` ↦ the optimal
action values ``Q*(R)`` (and ``V*``) of a [`TabularMDP`][torch_mapirl.mdp.TabularMDP]:
[`OptimalQ`][torch_mapirl.qstar.OptimalQ] is that map as an ``nn.Module`` (and
[`optimal_q`][torch_mapirl.qstar.optimal_q] the one-call form). It is Algorithm 1 of the paper
(docs/math.md, Algorithm 1: the region cache) inside a ``torch.autograd.Function``:

* **Region test (Corollary 1).** ``π`` is optimal for ``R`` iff ``Q^π(s, a) ≤ V^π(s)`` for all
  ``(s, a)``. With a cached factorization of ``I − γT^π`` the test costs one solve and one
  sparse mat-vec; ``H^π`` is never formed. Ties within the tie threshold count as inside.
* **Hit.** The reward lies in a cached region: ``Q* = Q^π(R)`` comes from that solve, and no MDP
  is solved. The cache is scanned most-recently-used first, at most ``scan_limit`` regions.
* **Miss.** Policy iteration (after optional value-iteration *presweeps* on large MDPs),
  warm-started from the greedy improvement of the least-violated region just tested, and its
  ⟨π, factorization⟩ is stored in a bounded LRU.
* **Backward (Theorem 3, adjoint form).** For ``c = ∂L/∂Q``: ``y = (I − γT^π)^{-T}(γ Tᵀ c)`` and
  ``∂L/∂R = c + (E^π)ᵀ y``: one transposed solve with the region's own factorization. Inside a
  region ``Q*`` is linear in ``R``; its tangent and adjoint maps are each other's derivatives,
  so Hessian-vector products and ``torch.func`` transforms cost one solve per direction.

The three cache modes give bit-identical values and gradients away from region faces:
``"cached"`` (the region cache), ``"warm"`` (policy iteration warm-started from the previous
policy) and ``"cold"`` (policy iteration from scratch every call: the paper's baseline).
[`CacheInfo`][torch_mapirl.qstar.CacheInfo] counts hits, misses and factorizations.

The rooms inside: ``_module`` (the module, its public ``solve`` and its Function), ``_solution``
(what a solve returns, and its linearization ``J``), ``_adjoint`` (the linear maps of any
order), ``_region_cache`` (the LRU of regions), ``_presweep`` (value-iteration sweeps before a
miss's policy iteration).
"""

from torch_mapirl.qstar._adjoint import Linearization
from torch_mapirl.qstar._module import (
    CACHE_MODES,
    DEFAULT_CACHE_BYTES,
    OptimalQ,
    optimal_q,
)
from torch_mapirl.qstar._region_cache import (
    CACHE_COUNTERS,
    CacheInfo,
)
from torch_mapirl.qstar._solution import Solution

__all__ = ["OptimalQ", "optimal_q", "Solution", "Linearization", "CacheInfo", "CACHE_MODES"]
