"""Every fit of Table 2's posterior in its own row: shape, diagnostics, both estimators' scores."""

from __future__ import annotations

from mapirl_paper.posterior_fit_rows import per_fit_section


def _record(seed, rhat, *, features=36, settings=None, diagnostics="rank-normalized split"):
    return {
        "method": "BIRL-G (NUTS)", "grid": "24x24", "features": features, "seed": seed, "rhat_max": rhat,
        "ess_min": 312.4, "seconds": 203.6, "reward_error": 0.71234, "value_loss": 0.14567,
        "map": {"reward_error": 0.66543, "value_loss": 0.19031},
        "settings": settings or {"num_chains": 4, "warmup_steps": 150, "num_samples": 150},
        "sampler": {"divergences": 3, "potential_calls": 95677, "diagnostics": diagnostics},
    }  # fmt: skip


def test_each_fit_has_a_row_with_its_shape_verdict_and_scores():
    section = per_fit_section([_record(1, 1.0123), _record(0, 1.0049)])
    rows = [line for line in section.splitlines() if line.startswith("| BIRL-G")]
    assert rows == [
        "| BIRL-G (NUTS) | 24x24 | 36 | 0 | 4 × (150 + 150) | 1.005 | yes | 312 | 3 | 95677 | 204 | "
        "0.7123 / 0.1457 | 0.6654 / 0.1903 |",
        "| BIRL-G (NUTS) | 24x24 | 36 | 1 | 4 × (150 + 150) | 1.012 | no | 312 | 3 | 95677 | 204 | "
        "0.7123 / 0.1457 | 0.6654 / 0.1903 |",
    ]  # sorted by set; mixed only at R-hat ≤ 1.01


def test_a_thinned_sampler_shows_its_thinning_and_cells_sort_by_d():
    thinned = {"num_chains": 4, "warmup_steps": 200, "num_samples": 400, "thinning": 4}
    section = per_fit_section([_record(0, 1.3, features=144, settings=thinned), _record(0, 1.0)])
    rows = [line for line in section.splitlines() if line.startswith("| BIRL-G")]
    assert rows[0].startswith("| BIRL-G (NUTS) | 24x24 | 36 |")
    assert "| 144 | 0 | 4 × (200 + 400 × 4) | 1.300 | no |" in rows[1]


def test_a_record_made_with_the_earlier_estimator_is_marked_and_explained():
    section = per_fit_section([_record(0, 1.0049, diagnostics=None), _record(1, 1.0049)])
    earlier, current = (line for line in section.splitlines() if line.startswith("| BIRL-G"))
    assert "| 1.005† | yes | 312† |" in earlier and "| 1.005 | yes | 312 |" in current
    assert "marked †: those fits ran before these estimators" in section


def test_no_records_no_section():
    assert per_fit_section([]) == ""
