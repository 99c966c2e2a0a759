r"""Certified stationarity and steps off kinks for a piecewise-smooth log posterior.

``Q*`` is piecewise linear in the reward: inside an optimality region it is the linear map of
the region's policy, and on the faces between regions actions tie and the derivative jumps. So
the log posterior ``f(θ)`` is piecewise smooth, with kinks on the faces. L-BFGS with a smooth line
search may stop on a kink: its gradient there is the gradient of one piece (the tie-break the
solver picked), the line search along it finds no ascent, the objective "stops changing", and a
change-based rule would call the start converged although other directions rise.

Before [`fit_map`][torch_mapirl.fit_map] reports a converged status it asks [`certify`][]. It
follows gradient sampling (Burke, Lewis & Overton, *A robust gradient sampling algorithm for
nonsmooth, nonconvex optimization*, SIAM J. Optim. 15, 2005), turned to ascent and to a box:

1. **Sample.** Gradients at ``θ ± ε u`` for random unit ``u`` (antithetic pairs), projected
   onto the box. Where ``f`` is smooth, ``g(θ + εu) + g(θ − εu) = 2 g(θ) + O(ε²)``; where a face
   lies within ``ε``, the two sides' gradients break that symmetry. A smooth point costs two
   pairs; near a kink the bundle grows to ``d + 1`` samples (the theory's minimum).
2. **Probe.** Directions: the projected gradient at θ, the minimum-norm element of the convex
   hull of the sampled gradients (the steepest ascent direction of the ε-neighbourhood; it runs
   along the face where a maximum sits on one), and the sampled gradients of largest norm
   (ascent where ``f`` is locally a maximum of pieces, as at an all-tied start ``θ = 0``).
3. **Search.** Backtracking along every probe direction, from a step of ``max(1, ‖θ‖)`` down to
   the step whose first-order gain would be the tolerance.

The point is **certified** when no probe and no sampled point gains more than
``rtol·max(1, |f|)``, the change the ``rtol`` rule accepts as no change, at the radius
``ε = 10⁻⁶·max(1, ‖θ‖∞)``. Otherwise the best gain found is a **kink step**: ``fit_map`` takes
it and goes on. The measures are kept in a [`Stationarity`][]. The certificate tests the
probed directions; it is not a proof over all directions.

The samples are drawn from a generator seeded with the step number, so a fit stays bit for
bit reproducible. The method needs nothing from the likelihood but values and gradients, so it
also serves neural reward models.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

from torch_mapirl.fitting._hull import min_norm_element
from torch_mapirl.fitting._optimizers import feasible_ascent

__all__ = ["Stationarity", "KinkProbe", "certify", "SAMPLING_RADIUS"]

#: Sampling radius of the certificate, relative to ``max(1, ‖θ‖∞)``. Measured: dropping a second
#: round at 10⁻⁹ (gradient sampling's shrinking radius) left 14 of the 15 benchmark fits' log
#: posteriors unchanged and raised one (32²/256, set 2); the invariance tests pass either way.
SAMPLING_RADIUS = 1e-6
#: Antithetic pairs sampled first; a point whose pairs are all symmetric counts as smooth.
_SMOOTH_PAIRS = 2
#: Most and fewest samples of a bundle near a kink (the theory asks for d + 1).
_MAX_BUNDLE = 64
_MIN_BUNDLE = 8
#: The probes' line searches start at this multiple of the optimizer's last step.
_HINT_FACTOR = 4.0
#: Backtracking factor and most trials of a probe's line search. Measured on the benchmark
#: cells: 0.1 took 1.35× the plain fit's time where 0.25 took 1.39×, at log posteriors lower by
#: 3·10⁻³ on average over the 15 fits (the landscape is rugged; paths part).
_SHRINK = 0.1
_MAX_TRIALS = 30
#: How far from symmetric a pair of sampled gradients may be and still count as smooth.
_SYMMETRY_RTOL = 1e-3


@dataclass(frozen=True)
class Stationarity:
    r"""The stationarity measures of a fit's end point ([`certify`][]).

    Attributes:
        certified: No probe direction raised the log posterior by more than ``tolerance``:
            the point is stationary for the piecewise-smooth objective on the box, as far as
            the probes tell. Only a certified point gets a converged status.
        gradient_norm: Norm of the projected gradient at θ (of the piece the solver's
            tie-break picked).
        hull_norm: Norm of the minimum-norm element of the convex hull of the projected
            gradients sampled within ``radius``: the ε-stationarity measure of gradient
            sampling (small at a smooth maximum and at a maximum on a kink).
        largest_slope: The largest one-sided directional derivative found, ``(f(θ + t d) −
            f(θ))/t`` for a unit feasible probe ``d`` at its smallest trial step; ``≤ 0`` or
            small at a maximum.
        largest_gain: The largest increase of the log posterior any probe found.
        tolerance: The gain below which a probe counts as no ascent (``rtol·max(1, |f|)``).
        kinked: The sampled gradients showed a kink within ``radius``.
        radius: The sampling radius.
        samples: Gradients sampled.
        probes: Directions searched.
        evaluations: Evaluations of the log posterior the certificate spent.
    """

    certified: bool
    gradient_norm: float
    hull_norm: float
    largest_slope: float
    largest_gain: float
    tolerance: float
    kinked: bool
    radius: float
    samples: int
    probes: int
    evaluations: int

    @classmethod
    def of_gradient(cls, gradient_norm: float, tolerance: float) -> Stationarity:
        """The measures of a point that was not probed (a timed-out fit): its gradient only.

        Args:
            gradient_norm: The projected gradient norm at the point.
            tolerance: The gain tolerance the fit used.

        Returns:
            An uncertified [`Stationarity`][] whose slope is the gradient norm.
        """
        return cls(False, gradient_norm, gradient_norm, gradient_norm, math.nan, tolerance, False, 0.0, 0, 0, 0)

    def describe(self) -> str:
        """One line for messages: the measures that decide.

        Returns:
            The line.
        """
        return (
            f"largest directional derivative found {self.largest_slope:.3g}, largest gain {self.largest_gain:.3g} "
            f"(tolerance {self.tolerance:.3g}), projected gradient norm {self.gradient_norm:.3g}, "
            f"sampled-hull norm {self.hull_norm:.3g}{' near a kink' if self.kinked else ''}"
        )


@dataclass(frozen=True)
class KinkProbe:
    """What [`certify`][] found: the measures, and a better point when one exists.

    Attributes:
        stationarity: The measures.
        theta: The best point found (flat), or ``None`` when the point is certified.
        log_posterior: Its log posterior (``None`` with ``theta``).
    """

    stationarity: Stationarity
    theta: Tensor | None
    log_posterior: float | None


class _Evaluator:
    """The log posterior and its projected ascent gradient at flat points, counted."""

    def __init__(self, value_and_gradient: Callable[[Tensor], tuple[float, Tensor]], low, high) -> None:
        self._value_and_gradient = value_and_gradient
        self.low, self.high = low, high
        self.evaluations = 0

    def project(self, theta: Tensor) -> Tensor:
        """``theta`` clamped into the box."""
        if self.low is None:
            return theta
        return torch.maximum(self.low, torch.minimum(self.high, theta))

    def feasible(self, theta: Tensor, ascent: Tensor) -> Tensor:
        """``ascent`` without the components that push out of the box at ``theta``."""
        return ascent if self.low is None else feasible_ascent(theta, ascent, self.low, self.high)

    def __call__(self, theta: Tensor) -> tuple[float, Tensor]:
        self.evaluations += 1
        return self._value_and_gradient(theta)


def certify(
    value_and_gradient: Callable[[Tensor], tuple[float, Tensor]],
    theta: Tensor,
    value: float,
    gradient: Tensor,
    *,
    rtol: float,
    bounds: tuple[Tensor, Tensor] | None = None,
    seed: int = 0,
    step_hint: float | None = None,
) -> KinkProbe:
    r"""Certify that θ is stationary, or find a point that is higher (see the module docstring).

    Args:
        value_and_gradient: ``θ ↦ (log posterior, its gradient)`` at a flat θ (leaves the model
            at that θ; the caller restores its own).
        theta: ``(d,)`` the point, inside the box.
        value: The log posterior at ``theta``.
        gradient: ``(d,)`` its gradient there (of the solver's tie-break).
        rtol: Gains up to ``rtol·max(1, |value|)`` count as none.
        bounds: Flat ``(low, high)`` of the box, or ``None``.
        seed: Seeds the sampled directions (``fit_map`` passes the step number).
        step_hint: The length of the optimizer's last step that moved θ: the probes' line
            searches start at 4 times it (at most ``max(1, ‖θ‖)``), as steps near a maximum
            are short.

    Returns:
        The [`KinkProbe`][]: the measures, and the best point found when it is higher.
    """
    low, high = (None, None) if bounds is None else bounds
    evaluator = _Evaluator(value_and_gradient, low, high)
    theta = theta.detach()
    ascent = evaluator.feasible(theta, gradient.detach())
    tolerance = rtol * max(1.0, abs(value))
    scale = max(1.0, float(theta.abs().max()) if theta.numel() else 1.0)
    longest = max(scale, float(theta.norm()))
    first_step = longest if not step_hint else min(longest, _HINT_FACTOR * step_hint)
    search = _Search(evaluator, theta, value, tolerance, scale, first_step)
    generator = torch.Generator().manual_seed(int(seed))
    radius = SAMPLING_RADIUS * scale
    hull_norm, kinked, samples = float(ascent.norm()), False, 0
    search.probe(ascent)
    if search.best.theta is None:  # θ's own gradient did not rise: sample the neighbourhood
        bundle = _Bundle(evaluator, theta, ascent, radius, generator)
        hull_norm, kinked = bundle.explore(search)
        samples = bundle.samples
    stationarity = Stationarity(
        certified=search.best.theta is None,
        gradient_norm=float(ascent.norm()),
        hull_norm=hull_norm,
        largest_slope=search.largest_slope if math.isfinite(search.largest_slope) else 0.0,
        largest_gain=search.best.value - value,
        tolerance=tolerance,
        kinked=kinked,
        radius=radius,
        samples=samples,
        probes=search.probes,
        evaluations=evaluator.evaluations,
    )
    return KinkProbe(stationarity, search.best.theta, None if search.best.theta is None else search.best.value)


class _Best:
    """The highest point found so far, if it beats the start by more than the tolerance."""

    def __init__(self, value: float) -> None:
        self.value, self.theta = value, None

    def offer(self, theta: Tensor, value: float, tolerance: float, start: float) -> bool:
        if value - start > tolerance and value > self.value:
            self.value, self.theta = value, theta.clone()
            return True
        return False


class _Bundle:
    """Gradients sampled at antithetic points ``θ ± radius·u``, grown in rounds while they teach something.

    Round one is two pairs: if every pair is symmetric (``g₊ + g₋ ≈ 2g(θ)``) the point is
    smooth within the radius and nothing more is sampled. Near a kink each round doubles the
    bundle (up to the theory's ``d + 1`` samples, capped), probes the hull's direction, and stops
    once a step is found or the hull's norm no longer shrinks (the bundle has seen the pieces).
    """

    def __init__(self, evaluator: _Evaluator, theta: Tensor, ascent: Tensor, radius: float, generator) -> None:
        self.evaluator, self.theta, self.ascent = evaluator, theta, ascent
        self.radius, self.generator = radius, generator
        self.rows = [ascent]
        self.samples = 0
        self.kinked = False

    def explore(self, search: _Search) -> tuple[float, bool]:
        """Sample and probe; returns the last hull norm and whether a kink showed."""
        limit = min(_MAX_BUNDLE, max(self.theta.numel() + 1, _MIN_BUNDLE))
        pairs, previous = _SMOOTH_PAIRS, None
        while True:
            self._add_pairs(pairs, search)
            if not self.kinked:
                return float(self.ascent.norm()), False
            gradients = torch.stack(self.rows)
            hull = min_norm_element(gradients)
            hull_norm = float(hull.norm())
            search.probe(hull)
            norms = gradients.norm(dim=1)
            if hull_norm < 0.5 * float(norms.max()):  # pieces pointing apart: ascent may lie along one
                for index in torch.argsort(norms, descending=True).tolist():
                    if search.probe(gradients[index]):
                        break  # one new piece's direction per round
            done = search.best.theta is not None or self.samples >= limit
            # grow only while the hull's norm at least halves: near a maximum on a face it drops
            # fast once both sides are sampled, and slow shrinking is more of the same pieces
            if done or (previous is not None and hull_norm > 0.5 * previous):
                return hull_norm, True
            previous, pairs = hull_norm, max(1, min(len(self.rows), limit - self.samples) // 2)

    def _add_pairs(self, count: int, search: _Search) -> None:
        dimension = self.theta.numel()
        for _ in range(count):
            direction = torch.randn(dimension, generator=self.generator, dtype=self.theta.dtype).to(self.theta.device)
            direction = direction / direction.norm().clamp_min(torch.finfo(self.theta.dtype).tiny)
            pair = []
            for sign in (1.0, -1.0):
                point = self.evaluator.project(self.theta + sign * self.radius * direction)
                value, gradient = self.evaluator(point)
                search.offer(point, value)  # a jump up (a piecewise-constant term) is a step too
                pair.append(self.evaluator.feasible(self.theta, gradient.detach()))
            self.rows.extend(pair)
            self.samples += 2
            asymmetry = float((pair[0] + pair[1] - 2 * self.ascent).norm())
            spread = float((pair[0] - pair[1]).norm())
            size = max(float(self.ascent.norm()), float(pair[0].norm()), float(pair[1].norm()))
            self.kinked = self.kinked or asymmetry > _SYMMETRY_RTOL * spread + 1e-7 * size


class _Search:
    """Backtracking searches along probe directions; keeps the best point and the largest slope."""

    def __init__(self, evaluator: _Evaluator, theta, value, tolerance, scale, first_step) -> None:
        self.evaluator, self.theta, self.value, self.tolerance = evaluator, theta, value, tolerance
        self.scale, self.first_step = scale, first_step
        self.best = _Best(value)
        self.largest_slope = -math.inf
        self.probes = 0
        self._searched: list[Tensor] = []

    def offer(self, point: Tensor, value: float) -> None:
        """A sampled point: kept as the best if it is higher than the start beyond the tolerance."""
        if math.isfinite(value):
            self.best.offer(point, value, self.tolerance, self.value)

    def probe(self, direction: Tensor) -> bool:
        """Search along ``direction`` (normalized) unless it was searched already or is zero.

        Returns:
            Whether a search ran.
        """
        norm = float(direction.norm())
        if norm == 0.0 or not math.isfinite(norm):
            return False
        unit = direction / norm
        if any(float((unit - other).norm()) < 1e-3 for other in self._searched):
            return False  # the same direction twice would only repeat a search
        self._searched.append(unit)
        self.probes += 1
        self.largest_slope = max(self.largest_slope, self._line_search(unit, norm))
        return True

    def _line_search(self, direction: Tensor, predicted: float) -> float:
        """Search along ``direction``; offer the best higher point to ``best``; the slope at the last trial.

        The first trial is the hinted step, but at least the step whose first-order gain is 4
        tolerances. A trial that gains is grown (×10) while the gain grows; one that does not
        is shrunk (×0.1) until a gain appears or its first-order gain falls below the tolerance.
        """
        smallest = max(self.tolerance / predicted, 1e-12 * self.scale)
        step = min(max(self.first_step, 4.0 * smallest), max(self.scale, float(self.theta.norm())))
        slope, best_value, best_point = -math.inf, self.value, None
        for _ in range(_MAX_TRIALS):
            point = self.evaluator.project(self.theta + step * direction)
            moved = float((point - self.theta).norm())
            if moved == 0.0:
                return 0.0  # the box blocks this direction entirely
            trial, _ = self.evaluator(point)
            slope = (trial - self.value) / moved
            if math.isfinite(trial) and trial > best_value:
                if best_point is not None and trial - best_value <= self.tolerance:
                    best_value, best_point = trial, point
                    break  # growing no longer pays
                best_value, best_point = trial, point
                if trial - self.value > self.tolerance:
                    step /= _SHRINK  # a gain: try a longer step
                    continue
            if best_point is not None and best_value - self.value > self.tolerance:
                break  # the longer step lost what the shorter one had gained
            if step <= smallest:
                break
            step *= _SHRINK
        if best_point is not None:
            self.best.offer(best_point, best_value, self.tolerance, self.value)
        return slope
