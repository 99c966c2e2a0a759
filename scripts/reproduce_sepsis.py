"""ICU-Sepsis: MAP-BIRL and the soft-choice fit on logged clinician decisions, with P(action optimal | state).

Logged stays are simulated from the clinicians' empirical policy of the ICU-Sepsis MDP
(Choudhary, Gupta & Thomas 2024; ``data/icu_sepsis/PROVENANCE.md``). MAP-BIRL (Boltzmann
likelihood, Gaussian prior) is fitted and its Laplace posterior drawn; each draw's optimal
policy gives the posterior probability that each action is optimal in each state. The
soft-choice (dynamic logit) model is fitted by maximum likelihood with robust standard errors.
Writes ``results/sepsis.md`` and ``results/sepsis_optimal_actions.csv`` (the visited states).

    python scripts/reproduce_sepsis.py
    python scripts/reproduce_sepsis.py --stays 100 --draws 50     # a quick run
"""

from __future__ import annotations

import argparse
import os

import _harness  # noqa: F401  (puts the paper's harness, mapirl_paper, on the path)
import torch

import torch_mapirl as mi
from mapirl_paper.sepsis import (
    SoftOutcomeReward,
    feature_names,
    load_sepsis,
    optimal_action_probabilities,
    timed,
)
from torch_mapirl.studies import atomic_write_csv, atomic_write_text, positive_int

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MDP_FILE = os.path.join(ROOT, "data", "icu_sepsis", "icu_sepsis_mdp.npz")


def parse(argv=None) -> argparse.Namespace:
    """Parse the command line."""
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    p.add_argument("--stays", type=positive_int, default=500, help="logged ICU stays (trajectories)")
    p.add_argument("--horizon", type=positive_int, default=20, help="longest stay, in decision steps")
    p.add_argument("--beta", type=float, default=10.0, help="MAP-BIRL's Boltzmann confidence β")
    p.add_argument("--draws", type=positive_int, default=200, help="Laplace posterior draws")
    p.add_argument("--seed", type=int, default=0, help="seed of the logged stays and the draws")
    p.add_argument("--out", default=os.path.join(ROOT, "results"), help="results folder")
    args = p.parse_args(argv)
    if not args.beta > 0:
        p.error(f"--beta must be > 0; got {args.beta}")
    return args


def action_name(action: int) -> str:
    """``f/v``: the fluid and vasopressor levels of an action."""
    return f"{action // 5}/{action % 5}"


def main(argv=None) -> None:
    """Fit both models, draw the posterior, write the tables."""
    args = parse(argv)
    problem = load_sepsis(MDP_FILE)
    mdp, names = problem.mdp, feature_names()
    demos = mi.Demonstrations.sample(
        mdp, problem.clinician_policy, args.stays, args.horizon, args.seed, terminal=problem.terminal
    )
    print(f"{len(demos)} logged stays, {demos.total_steps} decisions")

    birl = mi.LogPosterior(
        mi.LinearReward(mdp), mi.GaussianPrior(0.0, 1.0), mi.BoltzmannLikelihood(mdp, demos, beta=args.beta)
    )
    birl_fit, birl_seconds = timed(mi.fit_map, birl)
    gaussian, laplace_seconds = timed(mi.laplace, birl, birl_fit)
    birl_table = mi.estimate(birl, birl_fit, names=names)
    draws = gaussian.sample(args.draws, torch.Generator().manual_seed(args.seed))
    optimal, draw_seconds = timed(optimal_action_probabilities, mdp, draws)
    print(
        f"MAP-BIRL: {birl_fit.status.value} in {birl_fit.steps} steps, {birl_seconds:.1f} s; "
        f"Laplace {laplace_seconds:.2f} s"
    )

    soft = mi.LogPosterior(SoftOutcomeReward(mdp), None, mi.SoftChoiceLikelihood(mdp, demos))
    soft_fit, soft_seconds = timed(mi.fit_map, soft)
    soft_table, se_seconds = timed(mi.estimate, soft, soft_fit, covariance="robust", names=names)
    print(
        f"soft choice: {soft_fit.status.value} in {soft_fit.steps} steps, {soft_seconds:.1f} s; SEs {se_seconds:.1f} s"
    )
    print(soft_table.summary(title="Soft-choice (dynamic logit) maximum likelihood"))

    rows, text = state_rows(problem, demos, optimal), []
    text.append(report(args, demos, birl_fit, birl_seconds, laplace_seconds, draw_seconds, rows))
    text.append("```\n" + birl_table.summary(title="MAP-BIRL: Laplace posterior") + "\n```")
    text.append("```\n" + soft_table.summary(title="Soft-choice (dynamic logit) maximum likelihood") + "\n```")
    text.append(f"Soft-choice fit: {soft_fit.status.value}, {soft_fit.steps} steps, {soft_seconds:.1f} s; "
                f"robust standard errors {se_seconds:.1f} s.")  # fmt: skip
    os.makedirs(args.out, exist_ok=True)
    atomic_write_text(os.path.join(args.out, "sepsis.md"), "\n\n".join(text) + "\n")
    atomic_write_csv(os.path.join(args.out, "sepsis_optimal_actions.csv"), rows, list(rows[0]))
    print(text[0])
    print(f"wrote {os.path.join(args.out, 'sepsis.md')} and sepsis_optimal_actions.csv")


def state_rows(problem, demos, optimal) -> list[dict]:
    """One row per visited state: visits, SOFA, the clinicians' and the posterior's top actions."""
    visits = torch.bincount(demos.states[demos.mask], minlength=problem.mdp.num_states)
    rows = []
    for s in visits.nonzero().flatten().tolist():
        clinician = int(problem.clinician_policy[s].argmax())
        best = int(optimal[s].argmax())
        rows.append({
            "state": s, "visits": int(visits[s]), "sofa": round(float(problem.sofa[s]), 2),
            "clinician_top": action_name(clinician),
            "clinician_top_share": round(float(problem.clinician_policy[s, clinician]), 3),
            "posterior_top": action_name(best), "p_posterior_top_optimal": round(float(optimal[s, best]), 3),
            "p_clinician_top_optimal": round(float(optimal[s, clinician]), 3),
        })  # fmt: skip
    return sorted(rows, key=lambda r: -r["visits"])


def report(args, demos, fit, fit_seconds, laplace_seconds, draw_seconds, rows) -> str:
    """The Markdown summary of the posterior over optimal actions."""
    visits = torch.tensor([r["visits"] for r in rows], dtype=torch.float64)
    top = torch.tensor([r["p_posterior_top_optimal"] for r in rows], dtype=torch.float64)
    clinician = torch.tensor([r["p_clinician_top_optimal"] for r in rows], dtype=torch.float64)
    agree = torch.tensor([r["posterior_top"] == r["clinician_top"] for r in rows], dtype=torch.float64)
    share = lambda mask: float((visits * mask).sum() / visits.sum())  # noqa: E731 - visit-weighted share
    lines = [
        f"## ICU-Sepsis: {len(demos)} simulated stays, {demos.total_steps} logged decisions (seed {args.seed})",
        "",
        f"MAP-BIRL (β = {args.beta:g}, N(0, 1) prior on the four weights): {fit.status.value} in {fit.steps} steps, "
        f"{fit_seconds:.1f} s; Laplace {laplace_seconds:.2f} s; "
        f"{args.draws} posterior draws solved in {draw_seconds:.1f} s.",
        "",
        f"Over the {len(rows)} visited states (weighted by visits): the posterior's most probable optimal action "
        f"is the clinicians' most frequent one in {100 * share(agree):.1f}% of decisions; it is optimal with "
        f"posterior probability ≥ 0.9 in {100 * share(top >= 0.9):.1f}%, 0.5–0.9 in "
        f"{100 * share((top >= 0.5) & (top < 0.9)):.1f}% and < 0.5 in {100 * share(top < 0.5):.1f}%; the clinicians' "
        "most frequent action has a mean posterior probability of being optimal of "
        f"{float((visits * clinician).sum() / visits.sum()):.3f}.",
        "",
        "| state | visits | SOFA | clinicians' top action (share) | posterior's top action (P optimal) "
        "| P(clinicians' top optimal) |",
        "|---|---|---|---|---|---|",
    ]  # fmt: skip
    for r in rows[:10]:
        lines.append(
            f"| {r['state']} | {r['visits']} | {r['sofa']} | {r['clinician_top']} ({r['clinician_top_share']}) "
            f"| {r['posterior_top']} ({r['p_posterior_top_optimal']}) | {r['p_clinician_top_optimal']} |"
        )
    lines.append("")
    lines.append("Actions are written fluids/vasopressors, each level 0–4 (0/0: neither).")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
