r"""Tables 3–4: BIRL vs MAP-B on the racetrack, slow and fast experts, 10 sets × 5 episodes.

The setting is in docs/math.md, The racetrack of Tables 3 and 4.
Both methods share the prior (``N(1, 1)`` on the goal weight, ``N(0, 1)`` on the rest, on
``[−2, 2]^5``) and the Boltzmann likelihood, and start from the same prior draw. A learned
weight is scored by its greedy policy's *exact* expected per-episode counts
([`episode_statistics`][torch_mapirl.envs.episode_statistics]: the state distribution propagated from the
start line to the goal), which is Table 4's "statistics of simulated policies" without
Monte-Carlo noise. Records are resumable study tasks ([`studies`][torch_mapirl.studies]).
"""

from __future__ import annotations

import itertools
import os
import statistics

import torch

from mapirl_paper.paper import TABLE3, TABLE4
from mapirl_paper.problems import RACETRACK_EXPERTS, build_posterior, make_problem
from torch_mapirl.baselines import PolicyWalk
from torch_mapirl.envs import FEATURE_NAMES, STATISTICS, episode_statistics
from torch_mapirl.errors import ArgumentError
from torch_mapirl.fitting import fit_map
from torch_mapirl.metrics import optimal_policy
from torch_mapirl.studies import Task, atomic_write_csv, atomic_write_text, read_results

__all__ = [
    "RACETRACK_HYPERPARAMETERS",
    "WEIGHT_QUANTITIES",
    "fit_racetrack",
    "racetrack_tasks",
    "write_racetrack",
    "sign_flip_test",
    "CSV_COLUMNS",
]

#: Open choices, fixed once (reasons in docs/results.md).
RACETRACK_HYPERPARAMETERS = {
    "beta": 100.0,  # the gridworld study's β: the paper gives none for either domain
    "map_steps": 500,
    "birl_samples": 10_000,  # as in Table 2 (PolicyWalk's default): ≈1.5–2 min per set at 9–12 ms per sample
    "birl_burn_in": 0.2,
    "birl_step": 0.1,  # PolicyWalk's default 0.05·(high − low)/2 on [−2, 2]
}
WEIGHT_QUANTITIES = ("w_goal", "w_offtrack", "w_zero", "w_low", "w_high")
CSV_COLUMNS = ("expert", "method", "quantity", "mean", "std", "n", "paper")
METHODS = ("BIRL", "MAP-B")


def fit_racetrack(expert: str, method: str, seed: int, overrides: dict | None = None) -> dict:
    """Fit ``method`` (``"BIRL"`` or ``"MAP-B"``) to training set ``seed`` of an expert.

    Returns a record with the learned weight, its policy's Table 4 statistics, the cost, and
    (for the rollout figure) nothing else: policies are recomputed from the weight when needed.
    """
    hp = {**RACETRACK_HYPERPARAMETERS, **(overrides or {})}
    unknown = set(hp) - set(RACETRACK_HYPERPARAMETERS)
    if unknown:
        raise ArgumentError(f"overrides has unknown hyperparameters {sorted(unknown)}")
    problem = make_problem("racetrack", expert=expert, seed=seed)
    posterior = build_posterior(problem, "boltzmann", "gaussian", beta=hp["beta"])
    if method == "MAP-B":
        result = fit_map(posterior, max_steps=hp["map_steps"])
        weight, seconds, extra = (
            result.weight.detach(),
            result.runtime,
            {"steps": result.steps, "status": result.status.value},
        )
    elif method == "BIRL":
        walk = PolicyWalk(
            posterior,
            step_size=hp["birl_step"],
            num_samples=hp["birl_samples"],
            burn_in=hp["birl_burn_in"],
            generator=problem.generator,
            initial=posterior.theta().detach(),
        )
        result = walk.run(warn=False)  # the study reports ESS itself
        weight, seconds = result.mean, result.runtime
        extra = {"acceptance_rate": result.acceptance_rate, "seconds_per_sample": result.runtime / walk.num_samples}
    else:
        raise ArgumentError(f"method must be one of {list(METHODS)}; got {method!r}")
    stats = episode_statistics(problem.mdp, optimal_policy(problem.mdp, problem.mdp.linear_reward(weight)))
    return {
        "expert": expert,
        "method": method,
        "seed": seed,
        "weight": weight.tolist(),
        "statistics": stats,
        "seconds": seconds,
        "demonstration_lengths": problem.demonstrations.lengths.tolist(),
        "overrides": overrides or {},
        **extra,
    }


def racetrack_tasks(
    out_dir: str, *, experts=("slow", "fast"), methods=METHODS, seeds=range(10), overrides: dict | None = None
) -> list[Task]:
    """One task per (expert, method, training set)."""
    return [
        Task(
            os.path.join(out_dir, "fits", expert, method, f"seed{seed}.json"),
            "mapirl_paper.racetrack:fit_racetrack",
            {"expert": expert, "method": method, "seed": seed, "overrides": overrides},
            10.0 if method == "BIRL" else 1.0,
        )
        for expert, method, seed in itertools.product(experts, methods, seeds)
    ]


def sign_flip_test(differences: list[float], *, atol: float = 1e-6) -> float:
    """Two-sided p-value of the exact paired sign-flip (permutation) test of mean zero.

    Under the null each paired difference is symmetric about 0, so all ``2^n`` sign patterns
    are equally likely; the p-value is the fraction whose |mean| is at least the observed one.
    Exact and distribution-free (n ≤ 20 enumerates at most 10⁶ patterns). Differences with
    ``|d| ≤ atol`` are zeros: two policies whose expected counts agree to 10⁻⁶ steps differ
    only by the series' truncation and rounding, and such "signs" must not count.
    """
    n = len(differences)
    if n == 0:
        return float("nan")
    if n > 20:
        raise ArgumentError(f"sign_flip_test enumerates 2^n patterns; n must be <= 20, got {n}")
    values = torch.tensor(differences, dtype=torch.float64)
    tolerance = max(atol, 1e-9 * float(values.abs().max()))
    values = torch.where(values.abs() <= tolerance, torch.zeros_like(values), values)
    signs = torch.tensor(list(itertools.product((1.0, -1.0), repeat=n)), dtype=torch.float64)
    means = (signs * values).mean(1).abs()
    observed = float(values.mean().abs())
    return float((means >= observed - tolerance).to(torch.float64).mean())


def _expert_row(expert: str) -> dict:
    problem = make_problem("racetrack", expert=expert, seed=0)
    return episode_statistics(problem.mdp, optimal_policy(problem.mdp, problem.true_reward))


def _paper(expert: str, method: str, quantity: str):
    if expert != "fast":
        return None
    if quantity in WEIGHT_QUANTITIES:
        return TABLE3[method][WEIGHT_QUANTITIES.index(quantity)][0]
    return TABLE4[method][STATISTICS.index(quantity)][0]


def write_racetrack(tasks: list[Task], out_dir: str) -> tuple[list[dict], dict]:
    """Aggregate finished tasks into ``racetrack.csv`` and ``racetrack.md``; returns (rows, tests).

    ``tests`` holds, per expert and statistic, the paired sign-flip p-value of BIRL − MAP-B and
    of the claim "MAP-B is closer to the expert" (|BIRL − expert| − |MAP-B − expert|).
    """
    records = list(read_results([t.path for t in tasks]).values())
    experts = list(dict.fromkeys(t.arguments["expert"] for t in tasks))
    rows, tests = [], {}
    for expert in experts:
        truth = dict(zip(WEIGHT_QUANTITIES, RACETRACK_EXPERTS[expert], strict=True))
        truth.update(_expert_row(expert))
        for quantity in WEIGHT_QUANTITIES + STATISTICS:
            rows.append(_row(expert, "expert", quantity, [truth[quantity]]))
        by_method = {}
        for method in METHODS:
            found = sorted(
                (r for r in records if r["expert"] == expert and r["method"] == method), key=lambda r: r["seed"]
            )
            by_method[method] = {r["seed"]: r for r in found}
            for i, quantity in enumerate(WEIGHT_QUANTITIES):
                rows.append(_row(expert, method, quantity, [r["weight"][i] for r in found]))
            for quantity in STATISTICS:
                rows.append(_row(expert, method, quantity, [r["statistics"][quantity] for r in found]))
        paired = sorted(set(by_method["BIRL"]) & set(by_method["MAP-B"]))
        tests[expert] = {}
        for quantity in STATISTICS:
            birl = [by_method["BIRL"][s]["statistics"][quantity] for s in paired]
            mapb = [by_method["MAP-B"][s]["statistics"][quantity] for s in paired]
            gap = [abs(b - truth[quantity]) - abs(m - truth[quantity]) for b, m in zip(birl, mapb, strict=True)]
            tests[expert][quantity] = {
                "n": len(paired),
                "birl_minus_map": statistics.fmean(b - m for b, m in zip(birl, mapb, strict=True)) if paired else None,
                "p_difference": sign_flip_test([b - m for b, m in zip(birl, mapb, strict=True)]),
                "closer_margin": statistics.fmean(gap) if paired else None,
                "p_closer": sign_flip_test(gap),
            }
    atomic_write_csv(os.path.join(out_dir, "racetrack.csv"), rows, CSV_COLUMNS)
    atomic_write_text(os.path.join(out_dir, "racetrack.md"), _markdown(rows, tests, experts))
    return rows, tests


def _row(expert, method, quantity, values) -> dict:
    mean = statistics.fmean(values) if values else None
    std = (statistics.stdev(values) if len(values) > 1 else 0.0) if values else None
    paper = _paper(expert, method, quantity)
    return {
        "expert": expert,
        "method": method,
        "quantity": quantity,
        "mean": "" if mean is None else f"{mean:.4f}",
        "std": "" if std is None else f"{std:.4f}",
        "n": len(values),
        "paper": "" if paper is None else f"{paper:.2f}",
    }


def _cell(row: dict) -> str:
    if row["mean"] == "":
        return "not run"
    text = f"{float(row['mean']):.2f}"
    if row["method"] != "expert":
        text += f" ± {float(row['std']):.2f}"
    return text + (f" [{row['paper']}]" if row["paper"] else "")


def _markdown(rows: list[dict], tests: dict, experts: list[str]) -> str:
    by_key = {(r["expert"], r["method"], r["quantity"]): r for r in rows}
    lines = [
        "# Tables 3–4 as measured (racetrack)",
        "",
        "Ours: mean ± sample std over the training sets; the paper's value in brackets (fast expert only).",
        "",
    ]
    for expert in experts:
        lines += [
            f"## {expert} expert",
            "",
            "Table 3 (learned weights):",
            "",
            "| | " + " | ".join(FEATURE_NAMES) + " |",
            "|---|" + "---|" * len(FEATURE_NAMES),
        ]
        for method in ("expert", *METHODS):
            lines.append(
                f"| {method} | " + " | ".join(_cell(by_key[(expert, method, q)]) for q in WEIGHT_QUANTITIES) + " |"
            )
        lines += [
            "",
            "Table 4 (expected per-episode steps of the learned policies, exact):",
            "",
            "| | " + " | ".join(q.removeprefix("steps_").replace("_", " ") for q in STATISTICS) + " |",
            "|---|" + "---|" * len(STATISTICS),
        ]
        for method in ("expert", *METHODS):
            lines.append(f"| {method} | " + " | ".join(_cell(by_key[(expert, method, q)]) for q in STATISTICS) + " |")
        lines += [
            "",
            "Paired sign-flip tests over the sets (BIRL − MAP-B, and |BIRL − expert| − |MAP-B − expert| "
            "> 0 means MAP-B is closer):",
            "",
            "| statistic | n | BIRL − MAP-B | p | closer margin | p |",
            "|---|---|---|---|---|---|",
        ]
        for quantity, t in tests[expert].items():
            if t["n"]:
                lines.append(
                    f"| {quantity} | {t['n']} | {t['birl_minus_map']:+.2f} | {t['p_difference']:.3f} "
                    f"| {t['closer_margin']:+.2f} | {t['p_closer']:.3f} |"
                )
        lines.append("")
    return "\n".join(lines)
