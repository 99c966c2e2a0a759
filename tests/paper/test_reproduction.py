"""Slow reproductions (``pytest -m slow``): the paper's MAP-B-G cell from the main job's defaults."""

from __future__ import annotations

import pytest

from mapirl_paper.train import train


@pytest.mark.slow
def test_map_b_g_24x24_d36_lands_near_the_paper(tmp_path):
    runs = [train(seed=seed, log_dir=str(tmp_path), progress=False) for seed in range(10)]
    reward_error = sum(r["reward_error"] for r in runs) / len(runs)
    value_loss = sum(r["value_loss"] for r in runs) / len(runs)
    # paper (Table 2): 0.83 and 0.16; measured with β = 100: 0.70 and 0.185
    assert 0.83 * 0.75 <= reward_error <= 0.83 * 1.2
    assert value_loss <= 0.25
