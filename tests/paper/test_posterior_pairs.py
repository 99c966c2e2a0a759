"""The posterior mean against the MAP, paired by training set, from the fit records."""

from __future__ import annotations

import math

from mapirl_paper.posterior_pairs import paired_section


def _record(seed, reward_error, map_reward_error, value_loss, map_value_loss, rhat, grid="24x24", features=36):
    return {
        "method": "BIRL-U (elliptical slices)", "grid": grid, "features": features, "seed": seed,
        "reward_error": reward_error, "value_loss": value_loss, "rhat_max": rhat, "seconds": 1800.0,
        "map": {"reward_error": map_reward_error, "value_loss": map_value_loss},
    }  # fmt: skip


def test_gaps_are_paired_per_set_with_their_standard_error_and_wins():
    records = [
        _record(0, 1.0, 1.5, 0.2, 0.1, 1.005),  # mean better on ‖w‖ (−0.5), worse on V (+0.1)
        _record(1, 2.0, 2.1, 0.3, 0.4, 1.200),  # better on both, not mixed
        _record(2, 3.0, 2.9, 0.1, 0.3, 1.010),  # worse on ‖w‖ (+0.1), better on V; mixed (≤ 1.01)
    ]
    section = paired_section(records)
    gaps = [-0.5, -0.1, 0.1]
    mean = sum(gaps) / 3
    error = math.sqrt(sum((g - mean) ** 2 for g in gaps) / 2 / 3)
    assert (
        f"| BIRL-U (elliptical slices) | 24x24 | 36 | ‖w* − w‖₂ | 3 | 2 | {mean:+.4f} ± {error:.4f} | 2 of 3 |"
        in section
    )
    assert "| V* − V^L | 3 | 2 | -0.0667 ± " in section  # gaps +0.1, −0.1, −0.2
    # the tally counts wins among the mixed sets separately (sets 0 and 2 mixed: one win each metric)
    assert "‖w* − w‖₂: better in 2 of 3 sets (1 of the 2 that mixed)" in section
    assert "V* − V^L: better in 2 of 3 sets (1 of the 2 that mixed)" in section
    assert "The 3 fits with records took 1.50 process-hours" in section


def test_one_set_has_no_standard_error_and_an_unmixed_cell_says_so():
    section = paired_section([_record(0, 1.0, 2.0, 0.1, 0.2, 1.3, grid="32x32", features=1024)])
    assert "| 32x32 | 1024 | ‖w* − w‖₂ | 1 | 0 | -1.0000 ± n.a. | 1 of 1 |" in section
    assert "(none of them mixed)" in section


def test_no_records_no_section():
    assert paired_section([]) == ""
