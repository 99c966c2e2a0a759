"""Benchmark the soft-choice fit against econirl's NFXP on Rust's (1987) group-4 panel, side by side.

Both estimate Table IX's model (90 mileage bins, keep cost −0.001·θ₁·x, replacement cost RC,
logit shocks) on the same 4292 choices (every bus-month but each bus's first) with the same
mileage-increment probabilities (estimated once, by ``torch_mapirl.estimation.estimate_transitions``),
at β = 0.9999 and β = 0. Ours is ``fit_map`` on a flat-prior ``LogPosterior`` with
``SoftChoiceLikelihood`` plus ``mi.estimate`` (observed-information standard errors); econirl's
is ``NFXPEstimator`` (BHHH outer loop, SA/NK polyalgorithm inner loop, its default standard
errors). Each fit is timed with everything it needs from a fresh model; ours is repeated and the
median reported; econirl's first (JIT-compiling) and second runs at its default tolerances are
both reported, and a third run at the strict tolerances of its own Table IX profile, against
which the estimates are compared (econirl's environment builds float32 transitions: it is given
the same float64 matrices as ours).

econirl is an optional benchmark dependency, never a library one::

    pip install econirl==0.1.1            # pulls JAX
    python benchmarks/econirl_rust.py     # ~1 minute with econirl, seconds without

Without econirl only our side runs. Results go to stdout as markdown and to
``benchmarks/results/econirl_rust.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import _harness  # noqa: F401  (puts the paper's harness, mapirl_paper, on the path)
import numpy as np
import torch

import torch_mapirl as mi
from mapirl_paper.rust1987 import NUM_BINS, bus_mdp, load_panel
from torch_mapirl.estimation import estimate_transitions, increment_transitions

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PANEL = os.path.join(ROOT, "data", "rust1987", "rust_bus_original.csv")
OUT = os.path.join(ROOT, "benchmarks", "results", "econirl_rust.json")


def the_data():
    """The group-4 choices (periods ≥ 2) as columns, and the increment probabilities of all moves."""
    panel = load_panel(PANEL, (4,))
    moves = mi.Demonstrations.from_table(
        {"id": panel["bus_id"], "period": panel["period"], "state": panel["mileage_bin"], "action": panel["replaced"]}
    )
    p = estimate_transitions(moves, NUM_BINS, 2, form="increments", resets={1: 0}).increment_probabilities
    later = panel["period"] > 1
    choices = {key: values[later] for key, values in panel.items()}
    return choices, p


def ours(choices, p, beta: float) -> dict:
    """One soft-choice fit with observed-information standard errors, timed from a fresh model."""
    started = time.perf_counter()
    mdp = bus_mdp(increment_transitions(p, NUM_BINS, 2, resets={1: 0}), beta)
    table = {"id": choices["bus_id"], "period": choices["period"]}
    table.update(state=choices["mileage_bin"], action=choices["replaced"])
    likelihood = mi.SoftChoiceLikelihood(mdp, mi.Demonstrations.from_table(table))
    posterior = mi.LogPosterior(mi.LinearReward(mdp), None, likelihood)
    result = mi.fit_map(posterior)
    estimates = mi.estimate(posterior, result)
    seconds = time.perf_counter() - started
    theta_1, rc = (float(v) for v in estimates.theta)
    se_1, se_rc = (float(v) for v in estimates.standard_errors)
    return {
        "theta_1": theta_1, "RC": rc, "se_theta_1": se_1, "se_RC": se_rc,
        "log_likelihood": estimates.log_likelihood, "observations": estimates.num_observations,
        "seconds": seconds, "steps": result.steps, "status": result.status.value,
    }  # fmt: skip


def econirl_fit(choices, p, beta: float, strict: bool = False) -> dict:
    """One econirl NFXP fit on the same data and transitions (raises ImportError without econirl)."""
    import pandas as pd
    from econirl.environments.rust_bus import RustBusEnvironment
    from econirl.estimation.nfxp import NFXPEstimator
    from econirl.preferences.linear import LinearUtility
    from econirl.replication.rust1987.tables import _df_to_panel

    started = time.perf_counter()
    frame = pd.DataFrame({k: choices[k] for k in ("bus_id", "period", "mileage_bin", "replaced")})
    env = RustBusEnvironment(
        operating_cost=0.001,
        replacement_cost=3.0,
        num_mileage_bins=NUM_BINS,
        mileage_transition_probs=tuple(float(v) for v in p),
        discount_factor=beta,
    )
    import jax.numpy as jnp

    # econirl's environment builds float32 transitions; give it the same float64 ones as ours
    transitions = jnp.asarray(increment_transitions(p, NUM_BINS, 2, resets={1: 0}).permute(1, 0, 2).numpy())
    # strict: the tolerances of econirl's own Table IX replication profile
    options = {"outer_tol": 1e-10, "inner_tol": 1e-13, "outer_max_iter": 2000} if strict else {}
    estimator = NFXPEstimator(verbose=False, **options)
    result = estimator.estimate(_df_to_panel(frame), LinearUtility.from_environment(env), env.problem_spec, transitions)
    seconds = time.perf_counter() - started
    theta_c, rc = (float(v) for v in np.asarray(result.parameters))
    se_c, se_rc = (float(v) for v in np.asarray(result.standard_errors))
    return {
        "theta_1": 1000.0 * theta_c, "RC": rc, "se_theta_1": 1000.0 * se_c, "se_RC": se_rc,
        "log_likelihood": float(result.log_likelihood), "observations": int(len(frame)),
        "seconds": seconds, "converged": bool(result.converged),
    }  # fmt: skip


def log_likelihood_at(choices, p, beta: float, theta_1: float, rc: float) -> float:
    """Our soft-choice log-likelihood at a given (θ₁, RC): which of two estimates is higher."""
    mdp = bus_mdp(increment_transitions(p, NUM_BINS, 2, resets={1: 0}), beta)
    table = {"id": choices["bus_id"], "period": choices["period"]}
    table.update(state=choices["mileage_bin"], action=choices["replaced"])
    likelihood = mi.SoftChoiceLikelihood(mdp, mi.Demonstrations.from_table(table))
    return float(likelihood(mdp.linear_reward(torch.tensor([theta_1, rc], dtype=torch.float64))))


def parse(argv=None) -> argparse.Namespace:
    """Parse the command line."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5, help="timed fits of ours per β (median reported)")
    p.add_argument("--betas", nargs="+", type=float, default=[0.9999, 0.0])
    p.add_argument("--out", default=OUT)
    args = p.parse_args(argv)
    if args.repeats < 1:
        p.error(f"--repeats must be >= 1; got {args.repeats}")
    return args


def main(argv=None) -> None:
    """Run both sides per β and print one table."""
    args = parse(argv)
    torch.set_num_threads(1)
    choices, p = the_data()
    report = {"p": [float(v) for v in p], "rows": []}
    print("| β | library | θ₁ (SE) | RC (SE) | log L | N | s per fit |\n|---|---|---|---|---|---|---|")
    for beta in args.betas:
        runs = [ours(choices, p, beta) for _ in range(args.repeats)]
        mine = dict(
            runs[-1], seconds=statistics.median(r["seconds"] for r in runs), all_seconds=[r["seconds"] for r in runs]
        )
        rows = [("torch_mapirl", mine)]
        try:
            rows.append(("econirl (first run)", econirl_fit(choices, p, beta)))
            rows.append(("econirl (second run)", econirl_fit(choices, p, beta)))
            rows.append(("econirl (strict tolerances)", econirl_fit(choices, p, beta, strict=True)))
        except ImportError as error:
            print(f"(econirl not installed: {error}; pip install econirl==0.1.1 to compare)")
        for name, r in rows:
            print(
                f"| {beta:g} | {name} | {r['theta_1']:.4f} ({r['se_theta_1']:.3f}) | {r['RC']:.4f} ({r['se_RC']:.3f}) "
                f"| {r['log_likelihood']:.5f} | {r['observations']} | {r['seconds']:.3f} |",
                flush=True,
            )
        entry = {"beta": beta, "torch_mapirl": mine}
        if len(rows) == 4:
            entry.update(econirl_first=rows[1][1], econirl_second=rows[2][1], econirl_strict=rows[3][1])
            theirs = rows[3][1]
            entry["max_abs_difference"] = {k: abs(mine[k] - theirs[k]) for k in ("theta_1", "RC", "log_likelihood")}
            entry["speedup_vs_second"] = rows[2][1]["seconds"] / mine["seconds"]
            entry["our_log_likelihood_at_econirl_estimate"] = log_likelihood_at(
                choices, p, beta, theirs["theta_1"], theirs["RC"]
            )
            print(
                f"β = {beta:g}: |Δθ₁| {entry['max_abs_difference']['theta_1']:.2e}, "
                f"|ΔRC| {entry['max_abs_difference']['RC']:.2e}, "
                f"|Δlog L| {entry['max_abs_difference']['log_likelihood']:.2e}; our log L at econirl's estimate "
                f"{entry['our_log_likelihood_at_econirl_estimate']:.10f}, at ours {mine['log_likelihood']:.10f}; "
                f"{entry['speedup_vs_second']:.0f}× faster than econirl's second run "
                "(differences against its strict run)"
            )
        report["rows"].append(entry)
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w", encoding="utf-8") as handle:
        json.dump(report, handle, indent=2)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
