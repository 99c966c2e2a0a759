r"""The paper's question for Table 2's posterior: the posterior mean against the MAP, set by set.

Each fit record holds both scores on one training set (the posterior mean's and, under
``"map"``, MAP-B's with the same prior). The two are compared per set, so that the spread
between training sets, which is much larger than the gap between the estimators, cancels.
Per cell and metric the section gives the mean of ``posterior − MAP`` with its standard error,
how many sets the posterior mean won, and how many of the fits mixed by the sampler's own
standard (R-hat ≤ 1.01): a fit that has not mixed scores a run's mean, not the posterior's.
"""

from __future__ import annotations

import math

__all__ = ["paired_section", "cell_order", "RHAT_MIXED"]

# the bound `sampler_problems` warns above: a fit past it has not mixed
RHAT_MIXED = 1.01
_METRIC_NAMES = {"reward_error": "‖w* − w‖₂", "value_loss": "V* − V^L"}


def cell_order(record: dict) -> tuple:
    """The sort key of a fit record's cell: method (so prior), grid side, then d."""
    return record["method"], int(record["grid"].split("x")[0]), int(record["features"])


def _cells(records: list[dict]) -> dict[tuple, list[dict]]:
    """Records grouped by (method, grid, d), in `cell_order`."""
    cells: dict[tuple, list[dict]] = {}
    for record in sorted(records, key=cell_order):
        cells.setdefault((record["method"], record["grid"], int(record["features"])), []).append(record)
    return cells


def _paired(group: list[dict], metric: str) -> tuple[float, float, int]:
    """Mean and standard error of ``posterior − MAP`` over the sets, and the posterior mean's wins."""
    gaps = [r[metric] - r["map"][metric] for r in group]
    mean = sum(gaps) / len(gaps)
    if len(gaps) > 1:
        variance = sum((g - mean) ** 2 for g in gaps) / (len(gaps) - 1)
        error = math.sqrt(variance / len(gaps))
    else:
        error = math.nan
    return mean, error, sum(g < 0 for g in gaps)


def _mixed(record: dict) -> bool:
    rhat = record.get("rhat_max")
    return rhat is not None and rhat <= RHAT_MIXED


def _of_mixed(wins: int, mixed: int) -> str:
    return "none of them mixed" if mixed == 0 else f"{wins} of the {mixed} that mixed"


def paired_section(records: list[dict]) -> str:
    """The markdown section that answers the paper's question from the fit records.

    Args:
        records: Fit records as ``fit_nuts_cell`` writes them.

    Returns:
        Markdown: a table per cell and metric, a tally per sampler, and the time the fits took.
    """
    if not records:
        return ""
    lines = [
        "## The paper's question: posterior mean against MAP, set by set",
        "",
        "Each row pairs the posterior mean and MAP-B (same prior) on the same training sets; a",
        f"negative gap means the posterior mean is closer. Mixed: fits with R-hat ≤ {RHAT_MIXED} on every",
        "coordinate (the others score a run's mean, not yet the posterior's).",
        "",
        "| method | grid | d | metric | sets | mixed | posterior − MAP (mean ± SE) | posterior mean better in |",
        "|---|---|---|---|---|---|---|---|",
    ]
    tally: dict[str, dict[str, list[int]]] = {}
    for (method, grid, features), group in _cells(records).items():
        mixed = sum(_mixed(r) for r in group)
        for metric, name in _METRIC_NAMES.items():
            mean, error, wins = _paired(group, metric)
            spread = "n.a." if math.isnan(error) else f"{error:.4f}"
            lines.append(
                f"| {method} | {grid} | {features} | {name} | {len(group)} | {mixed} | "
                f"{mean:+.4f} ± {spread} | {wins} of {len(group)} |"
            )
            counts = tally.setdefault(method, {}).setdefault(metric, [0, 0, 0, 0])
            counts[0] += wins
            counts[1] += len(group)
            counts[2] += sum(r[metric] < r["map"][metric] for r in group if _mixed(r))
            counts[3] += mixed
    lines.append("")
    for method, metrics in tally.items():
        parts = [
            f"{_METRIC_NAMES[m]}: better in {c[0]} of {c[1]} sets ({_of_mixed(c[2], c[3])})" for m, c in metrics.items()
        ]
        lines.append(f"- **{method}**, posterior mean against MAP: " + "; ".join(parts) + ".")
    seconds = sum(r["seconds"] for r in records)
    lines.append(
        f"- The {len(records)} fits with records took {seconds / 3600:.2f} process-hours "
        "(the sum of their wall times, MAP fit included; runs on two processes overlap)."
    )
    return "\n".join(lines) + "\n"
