r"""Table 2's posterior fit by fit: how each chain ran and what it scored, beside the MAP's score.

A cell's summary row pools its training sets; a reader who must decide which numbers to trust
needs each fit's own diagnostics (R-hat, ESS, divergences) and its own shape (chains, warm-up,
draws, thinning), since the cells were run with different budgets.
"""

from __future__ import annotations

from mapirl_paper.posterior_pairs import RHAT_MIXED, cell_order

__all__ = ["per_fit_section"]


def _shape(settings: dict) -> str:
    """``chains × (warm-up + draws)``, with ``× thinning`` where the sampler thinned."""
    draws = f"{settings.get('num_samples', '?')}"
    if settings.get("thinning", 1) > 1:
        draws += f" × {settings['thinning']}"
    return f"{settings.get('num_chains', '?')} × ({settings.get('warmup_steps', '?')} + {draws})"


#: Marks the R-hat and ESS of a record made before the rank-normalized diagnostics (its sampler
#: overview names no ``diagnostics``); `per_fit_section`'s note says what they were.
EARLIER_ESTIMATOR = "†"


def _row(record: dict) -> str:
    sampler = record.get("sampler", {})
    rhat = record["rhat_max"]
    verdict = "yes" if rhat <= RHAT_MIXED else "no"
    calls = sampler.get("potential_calls")
    mark = "" if sampler.get("diagnostics") else EARLIER_ESTIMATOR
    return (
        f"| {record['method']} | {record['grid']} | {record['features']} | {record['seed']} | "
        f"{_shape(record.get('settings', {}))} | {rhat:.3f}{mark} | {verdict} | {record['ess_min']:.0f}{mark} | "
        f"{sampler.get('divergences', '')} | {'' if calls is None else calls} | {record['seconds']:.0f} | "
        f"{record['reward_error']:.4f} / {record['value_loss']:.4f} | "
        f"{record['map']['reward_error']:.4f} / {record['map']['value_loss']:.4f} |"
    )


def per_fit_section(records: list[dict]) -> str:
    """The markdown section listing every fit record, sorted by method, grid, d and training set.

    Args:
        records: Fit records as ``fit_nuts_cell`` writes them.

    Returns:
        Markdown: one row per fit (its shape, R-hat, whether it mixed, ESS, divergences,
        potential evaluations, seconds, and both estimators' ‖w* − w‖₂ / V* − V^L); ``""``
        without records.
    """
    if not records:
        return ""
    lines = [
        "## Every fit",
        "",
        f"Mixed: R-hat ≤ {RHAT_MIXED} on every coordinate. Evaluations: the sampler's calls of the log",
        "posterior (with its gradient for NUTS). Seconds: the whole fit, its MAP fit included.",
        "R-hat is rank-normalized split R-hat and ESS the bulk ESS (Vehtari et al. 2021, as ArviZ),",
        f"except where marked {EARLIER_ESTIMATOR}: those fits ran before these estimators and their draws were",
        "not kept. Their R-hat is Pyro's split Gelman-Rubin and their ESS Geyer's sequence on the raw draws",
        "(not split, not rank-normalized, without the floor that bounds an antithetic chain's ESS).",
        "",
        "| method | grid | d | set | chains × (warm-up + draws) | R-hat max | mixed | ESS min | divergences "
        "| evaluations | s | posterior mean ‖w* − w‖₂ / V* − V^L | MAP-B, same set |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    lines += [_row(record) for record in sorted(records, key=lambda r: (*cell_order(r), int(r["seed"])))]
    return "\n".join(lines) + "\n"
