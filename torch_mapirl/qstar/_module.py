"""[`OptimalQ`][torch_mapirl.qstar.OptimalQ] and its autograd Function (see the package docstring for the algorithm)."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from torch_mapirl._arguments import as_tensor, check_int
from torch_mapirl._caller import warn_at_caller
from torch_mapirl.errors import ArgumentError, ConvergenceWarning
from torch_mapirl.mdp import (
    BACKENDS,
    CenteredReward,
    CheckedReward,
    TabularMDP,
    center_reward,
    check_reward,
    factored_policy_values,
    improve_policy,
    policy_loop,
)
from torch_mapirl.qstar._adjoint import Adjoint, Tangent, vmap_level
from torch_mapirl.qstar._presweep import presweep_policy
from torch_mapirl.qstar._region_cache import CACHE_COUNTERS, CacheInfo, Region, RegionCache, policy_key
from torch_mapirl.qstar._solution import Solution, Solved

__all__ = ["OptimalQ", "optimal_q", "CACHE_MODES"]

CACHE_MODES = ("cached", "warm", "cold")
#: Policy-iteration improvement steps on a miss before it gives up with a warning.
MAX_IMPROVEMENTS = 1000
#: Default memory budget of a region cache's factorizations (2 GiB).
DEFAULT_CACHE_BYTES = 2 * 2**30
#: ``presweeps="auto"``: sweeps before policy iteration on a miss from this many states on.
#: Measured (benchmarks/scale.py): 1.4× less time per evaluation at 10⁴ states; on the paper's
#: 24² and 32² grids they halve the factorizations but save no time, and stay off there.
PRESWEEP_MIN_STATES = 10_000
#: ``presweeps="auto"``: most sweeps per miss.
PRESWEEP_MAX = 400
#: ``presweeps="auto"``: from this many states on, where a factorization costs far more sweeps
#: (at 10⁶ states one takes 8–12 s, a sweep ~20 ms), a miss may sweep up to PRESWEEP_HUGE_MAX.
#: Measured on the 10⁶-state gridworld's first 7 steps (same path): 2000 against 400 took the
#: factorizations from 71 to 33 and the time from 1127 s to 927 s.
PRESWEEP_HUGE_STATES = 500_000
#: ``presweeps="auto"``: most sweeps per miss from PRESWEEP_HUGE_STATES states on.
PRESWEEP_HUGE_MAX = 2000


class OptimalQ(nn.Module):
    r"""Differentiable ``Q*`` (and ``V*``) of an MDP as a module with a region cache.

    Args:
        mdp: The MDP.
        cache_size: Regions kept in the LRU (``mode="cached"`` only).
        cache_bytes: Memory the LRU's factorizations may hold (bytes; ``None``: no limit).
            The default, 2 GiB, keeps all 64 regions up to about 10⁵ states (≈ 67 MB per
            sparse LU at 316²) and fewer beyond.
        mode: ``"cached"``, ``"warm"`` or ``"cold"`` (see the module docstring).
        scan_limit: Regions tested per evaluation before giving up and solving.
        backend: Linear-solve backend of policy iteration.
        presweeps: Most Bellman sweeps from the nearest region's values (while no region is
            held, from ``min(min R, 0)/(1 − γ)``) before policy iteration on a miss
            (``mode="cached"``; `torch_mapirl.qstar._presweep`): an int, or ``"auto"`` for
            none below 10 000 states, 400 from there and 2000 from 500 000 states on. ``Q*`` is
            unchanged (policy iteration still certifies it); at actions tied within the tie
            threshold the policy, and so the subgradient, may be another tied one, as with
            another warm start.

    Example:
        >>> q_star = OptimalQ(mdp)
        >>> reward = mdp.linear_reward(weight)        # weight requires grad
        >>> q = q_star(reward)                         # (S, A); backward runs one adjoint solve
        >>> q, v = q_star(reward, return_values=True)
        >>> q_star.cache_info().hit_rate
    """

    def __init__(
        self,
        mdp: TabularMDP,
        cache_size: int = 64,
        *,
        cache_bytes: int | None = DEFAULT_CACHE_BYTES,
        mode: str = "cached",
        scan_limit: int = 4,
        backend: str = "auto",
        presweeps: int | str = "auto",
    ) -> None:
        super().__init__()
        if mode not in CACHE_MODES:
            raise ArgumentError(f"mode must be one of {CACHE_MODES}; got {mode!r}")
        check_int(cache_size, "cache_size")
        check_int(scan_limit, "scan_limit")
        check_int(cache_bytes, "cache_bytes", allow_none=True)
        if not isinstance(mdp, TabularMDP):
            raise ArgumentError(f"mdp must be a TabularMDP; got {type(mdp).__name__}")
        if presweeps == "auto":
            presweeps = _auto_presweeps(mdp.num_states)
        check_int(presweeps, "presweeps", minimum=0)
        if backend not in BACKENDS:  # here, not at the first miss deep inside a fit
            raise ArgumentError(f"backend must be one of {BACKENDS}; got {backend!r}")
        mdp.require_discounted("OptimalQ")
        self.mdp = mdp
        self.mode = mode
        self.scan_limit = scan_limit
        self.backend = backend
        self.presweeps = presweeps
        self.cache = RegionCache(cache_size if mode == "cached" else 0, cache_bytes)
        self._previous: Tensor | None = None
        self._counts = dict.fromkeys(CACHE_COUNTERS, 0)

    def forward(self, reward: Tensor, *, return_values: bool = False):
        """``Q*(R)`` of shape ``(..., S, A)`` for a reward ``(..., S)`` or ``(..., S, A)``.

        Args:
            reward: The reward; gradients flow back to it through the adjoint solve.
            return_values: Also return ``V*`` of shape ``(..., S)``.

        Returns:
            (Tensor | tuple[Tensor, Tensor]): ``q`` or ``(q, values)``, in the MDP's dtype.
        """
        q, values, _ = _OptimalQ.apply(as_tensor(reward), self)
        return (q, values) if return_values else q

    def policy(self, reward: Tensor) -> Tensor:
        """The optimal policy ``(..., S)`` of ``reward`` (a cache hit or a solve, counted as usual)."""
        with torch.no_grad():
            return self.solve(reward).policies

    def region(self, reward: Tensor) -> Region:
        """The `Region` (policy and factorization) of one reward ``(S,)`` or ``(S, A)``."""
        with torch.no_grad():
            regions = self.solve(reward).regions
        if len(regions) != 1:
            raise ArgumentError(f"region() takes one reward, not a batch of {len(regions)}")
        return regions[0]

    def cache_info(self) -> CacheInfo:
        """Hits, misses, solves, factorizations, region tests and regions held."""
        return CacheInfo(
            **self._counts, regions=len(self.cache), capacity=self.cache.capacity, held_bytes=self.cache.held_bytes
        )

    def cache_clear(self) -> None:
        """Drop every region and reset the counters."""
        self.cache.clear()
        self._previous = None
        self._counts = dict.fromkeys(self._counts, 0)

    def __getstate__(self) -> dict:
        """Pickle without the regions: their SuperLU factorizations do not cross processes."""
        state = self.__dict__.copy()
        state["cache"] = RegionCache(self.cache.capacity, self.cache.max_bytes)
        state["_previous"] = None
        return state

    def _apply(self, fn, recurse=True):
        # Moving the module moves its MDP; cached factorizations belong to the old device and
        # dtype, so the regions are dropped (the counters are kept).
        moved = self.mdp.moved_by(fn)
        super()._apply(fn, recurse)
        if moved is not self.mdp:
            self.mdp = moved
            self.cache.clear()
            self._previous = None
        return self

    def extra_repr(self) -> str:
        """Mode, cache capacity and memory budget, and scan limit."""
        return (
            f"mode={self.mode!r}, cache_size={self.cache.capacity}, cache_bytes={self.cache.max_bytes}, "
            f"scan_limit={self.scan_limit}, presweeps={self.presweeps}"
        )

    # ------------------------------------------------------------------ the solve
    def solve(self, reward: Tensor, *, check: bool = True) -> Solution:
        """Solve every batch element of ``reward``, without a graph: ``Q*``, ``V*``, policies and regions.

        The reward is checked (shape, dtype, finiteness) and centred here, once on every route:
        [`forward`][] and every closed-form evaluation come through this method.

        Args:
            reward: ``(..., S)`` or ``(..., S, A)``.
            check: ``False`` when the caller built ``reward`` as one finite ``(S,)`` or
                ``(S, A)`` tensor of the MDP's dtype (a reward model's map of a finite θ), so
                that it is not checked again.

        Returns:
            The [`Solution`][torch_mapirl.qstar.Solution]; its ``linearization()`` is ``J``.
        """
        if check:
            checked = check_reward(self.mdp, as_tensor(reward))
        else:
            checked = CheckedReward(reward.detach().to(self.mdp.dtype), reward.dim() == 1, torch.Size())
        if checked.tensor.requires_grad:
            checked = CheckedReward(checked.tensor.detach(), checked.state_only, checked.batch)
        outputs = [self._solve_one(r) for r in checked.unbatched()]
        S, A = self.mdp.num_states, self.mdp.num_actions
        batch = checked.batch
        q = torch.stack([o.q for o in outputs]).reshape(*batch, S, A)
        values = torch.stack([o.values for o in outputs]).reshape(*batch, S)
        policies = torch.stack([o.region.policy for o in outputs]).reshape(*batch, S)
        return Solution(self.mdp, q, values, policies, [o.region for o in outputs], checked.state_only)

    def _solve_one(self, reward: CheckedReward) -> Solved:
        # Every test and solve sees the reward without its mid-range, so its offset moves no
        # tie and a cached region answers exactly as a fresh solve would (mdp.centering).
        centered = center_reward(reward, self.mdp.discount)
        start = start_values = None
        if self.mode == "cached":
            hit, start, start_values = self._scan_regions(centered)
            if hit is not None:
                return hit
        elif self.mode == "warm":
            start = self._previous
        self._counts["misses"] += 1
        self._counts["solves"] += 1
        if self.mode == "cached" and self.presweeps > 0:
            if start_values is None:  # no region yet: sweep up from a lower bound of V*
                start, start_values = self._lowest_start(centered)
            start, sweeps = presweep_policy(self.mdp, centered.reward, start_values, start, self.presweeps)
            self._counts["sweeps"] += sweeps
        if start is None:
            start = torch.zeros(self.mdp.num_states, dtype=torch.int64, device=self.mdp.device)
        # the reward was checked and centred once above: the loop runs on it as it is
        evaluated, policy, factorization, iterations, converged = improve_policy(
            self.mdp, centered, start, self.backend, MAX_IMPROVEMENTS
        )
        if not converged:
            warn_at_caller(
                f"OptimalQ: policy iteration stopped at {MAX_IMPROVEMENTS} improvement steps with the policy "
                "still changing",
                ConvergenceWarning,
            )
        self._counts["factorizations"] += iterations
        region = Region(policy, factorization, policy_key(policy))
        if self.mode == "cached":
            held = self.cache.insert(region)
            if held is not region:  # an equal region was held but not scanned: reuse its factors
                evaluated = factored_policy_values(self.mdp, centered.reward, held.policy, held.factorization)
                return Solved.of(centered, evaluated, held)
        self._previous = policy
        return Solved.of(centered, evaluated, region)

    def _scan_regions(self, centered: CenteredReward) -> tuple[Solved | None, Tensor | None, Tensor | None]:
        """Test the most recent regions (Corollary 1) for the centred reward.

        Returns:
            ``(hit, start, start_values)``: the solution from the first region that holds the
            reward (else ``None``), and otherwise the greedy step from the least-violated region
            tested (the first policy-iteration step, already paid for) with that region's values.
        """
        best_violation = start = start_values = None
        loop = policy_loop(self.mdp, self.backend)
        for region in self.cache.most_recent(self.scan_limit):
            self._counts["tests"] += 1
            evaluated, violation, threshold = loop.test(centered.reward, region.policy, region.factorization)
            if violation <= threshold:
                self._counts["hits"] += 1
                self.cache.touch(region)
                return Solved.of(centered, evaluated, region), None, None
            if best_violation is None or violation < best_violation:
                best_violation, start = violation, loop.greedy(evaluated.q, region.policy)
                start_values = evaluated.values
        return None, start, start_values

    def _lowest_start(self, centered: CenteredReward) -> tuple[Tensor, Tensor]:
        r"""Policy iteration's default start (action 0) and the values ``c = min(min R, 0)/(1 − γ)``.

        ``c`` is below ``V*`` and below its own Bellman update (``max_a R(s, a) + γc·ΣP ≥ c``,
        also where transitions leave the MDP, as ``c ≤ 0``), so sweeps from it rise toward
        ``V*`` as from a policy's values. Measured on the 316² gridworld: 400 sweeps and 4
        policy-iteration steps take 3.0 s where a cold policy iteration takes 9.5 s (22 steps).
        """
        mdp = self.mdp
        lowest = min(float(centered.reward.tensor.min()), 0.0) / (1.0 - mdp.discount)
        values = torch.full((mdp.num_states,), lowest, dtype=mdp.dtype, device=mdp.device)
        return torch.zeros(mdp.num_states, dtype=torch.int64, device=mdp.device), values


def _auto_presweeps(num_states: int) -> int:
    """The sweep cap of ``presweeps="auto"`` for an MDP of ``num_states`` states."""
    if num_states >= PRESWEEP_HUGE_STATES:
        return PRESWEEP_HUGE_MAX
    return PRESWEEP_MAX if num_states >= PRESWEEP_MIN_STATES else 0


class _OptimalQ(torch.autograd.Function):
    """``reward ↦ (Q*, V*)``; backward is the adjoint of Theorem 3, itself differentiable.

    Inside the reward's optimality region ``Q*`` is linear in the reward, so its derivative is
    the region's linear map ``J`` (`_adjoint`): backward applies ``Jᵀ``
    (one transposed solve), forward mode applies ``J`` (one plain solve), and both are
    autograd Functions of each other, so gradients of gradients work to any order. The
    derivative of ``J`` with respect to the reward is zero inside a region.
    """

    @staticmethod
    def forward(reward: Tensor, solver: OptimalQ):
        """Solve every batch element (cache hit or policy iteration).

        The third output is the solution itself (policies and regions): a non-tensor output,
        which autograd passes through untouched, so that `setup_context` receives it with the
        call's other outputs instead of through a side channel on the solver.
        """
        solution = solver.solve(reward)
        return solution.q, solution.values, solution

    @staticmethod
    def setup_context(ctx, inputs, output) -> None:
        """Keep the regions of the solve as the linearization ``J``."""
        reward, solver = inputs
        ctx.linearization = output[2].linearization(reward.dtype)

    @staticmethod
    def backward(ctx, grad_q: Tensor | None, grad_values: Tensor | None, _solution=None):
        """``∂L/∂R = Jᵀ(∂L/∂Q, ∂L/∂V)``: one transposed solve per batch element."""
        return Adjoint.apply(grad_q, grad_values, ctx.linearization), None

    @staticmethod
    def jvp(ctx, reward_tangent: Tensor, _):
        """``(dQ, dV) = J dR``: one plain solve per batch element (the solution has no tangent)."""
        dq, dv = Tangent.apply(reward_tangent, ctx.linearization)
        return dq, dv, None

    @staticmethod
    def vmap(info, in_dims, reward: Tensor, solver: OptimalQ):
        """Rewards batched by ``torch.func.vmap`` are solved as one batch."""
        if in_dims[0] is None:
            return _OptimalQ.apply(reward, solver), (None, None, None)
        level = vmap_level()
        q, values, solution = _OptimalQ.apply(reward.movedim(in_dims[0], 0), solver)
        # the rules of outer levels ran inside that call and put their dims first: this one follows
        solution.vmap_levels.append(level)
        return (q, values, solution), (0, 0, None)


def optimal_q(mdp: TabularMDP, reward: Tensor, *, return_values: bool = False, mode: str = "cold"):
    """Functional form of [`OptimalQ`][] without a persistent cache (one-off calls).

    Args:
        mdp: The MDP.
        reward: ``(..., S)`` or ``(..., S, A)``.
        return_values: Also return ``V*``.
        mode: ``"cold"`` (default) or ``"cached"``; a fresh module is made for every call,
            so a cache only helps within a batch.

    Returns:
        (Tensor | tuple[Tensor, Tensor]): ``q`` or ``(q, values)``, differentiable with respect to ``reward``.
    """
    return OptimalQ(mdp, mode=mode)(reward, return_values=return_values)
