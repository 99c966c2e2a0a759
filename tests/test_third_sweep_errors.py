"""The third sweep's unclear errors (issue 38): each class now refused with a message that names the rule."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import torch_mapirl as mi
from tests.helpers import random_mdp
from torch_mapirl import studies
from torch_mapirl._arguments import check_int, integer_like

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    "value, expected",
    [(3, 3), (np.int64(3), 3), (np.uint8(3), 3), (torch.tensor(3), 3), (True, None), (3.0, None), ("3", None)],
)
def test_one_rule_for_integer_like_arguments(value, expected):
    assert integer_like(value) == expected
    if expected is not None:
        assert check_int(value, "n") == expected
    else:
        with pytest.raises(mi.errors.ArgumentError, match="n must be an int >= 1"):
            check_int(value, "n")


def test_unsigned_and_numpy_trajectories_are_indices_and_huge_ones_are_too_large():
    demos = mi.Demonstrations(np.array([[0, 1, 2]], dtype=np.uint32), np.array([[1, 0, 1]]))
    assert demos.states.dtype == torch.int64 and demos.states.tolist() == [[0, 1, 2]]
    for states in (torch.tensor([[2**63 + 5]], dtype=torch.uint64), np.array([[2**64 - 1]], dtype=np.uint64)):
        with pytest.raises(mi.errors.DemonstrationError, match=r"states\[0, 0\] is too large for an index"):
            mi.Demonstrations(states, [[0]])
    table = {"id": [0], "period": [0], "state": np.array([2**64 - 1], dtype=np.uint64), "action": [0]}
    with pytest.raises(mi.errors.DemonstrationError, match=r"column 'state'\[0\] = .* is too large for an index"):
        mi.Demonstrations.from_table(table)


@pytest.mark.parametrize(
    "columns, kwargs, message",
    [
        ({"id": np.array([None, 1], dtype=object)}, {}, r"column 'id'\[0\] = None: every row needs a unit id"),
        ({"id": np.array([1.0, np.nan])}, {}, r"column 'id'\[1\] = .*nan: every row needs a unit id"),
        ({"id": np.array([[0], [1]])}, {}, r"column 'id' must be 1-D; got shape \(2, 1\)"),
        ({"id": np.array([0, 1])}, {"period": "id"}, "unit and period name the same column 'id'"),
        ({"id": np.array([1, "a"], dtype=object)}, {}, "column 'id' holds ids that cannot be ordered together"),
    ],
)
def test_bad_panel_columns_name_the_rule(columns, kwargs, message):
    table = {"period": np.array([0, 0]), "state": np.array([0, 1]), "action": np.array([0, 0]), **columns}
    with pytest.raises(mi.errors.DemonstrationError, match=message):
        mi.Demonstrations.from_table(table, **kwargs)


def test_an_abstract_choice_likelihood_says_what_to_implement():
    class Incomplete(mi.likelihoods.ChoiceLikelihood):
        pass

    mdp = random_mdp(4, 2)
    likelihood = Incomplete(mdp, mi.Demonstrations([[0, 1]], [[0, 1]]))
    with pytest.raises(NotImplementedError, match="Incomplete must implement log_choice_probabilities"):
        likelihood(torch.zeros(4, dtype=torch.float64))


@pytest.mark.parametrize("seed", [2**64, -(2**63) - 1, 2**70])
def test_seeds_beyond_64_bits_are_refused(seed):
    mdp = random_mdp(4, 2)
    with pytest.raises(mi.errors.MapIRLError, match=r"seed must lie in \[-2\*\*63, 2\*\*64\)"):
        mi.Demonstrations.sample(mdp, torch.zeros(4, dtype=torch.long), 2, 3, seed)


def test_priors_sample_with_int_seeds_and_shapes_and_say_what_they_do_not_state():
    prior = mi.GaussianPrior(0.0, 1.0)
    assert torch.equal(prior.sample((2,), 7), prior.sample((2,), torch.Generator().manual_seed(7)))
    assert prior.sample(3).shape == (3,)
    with pytest.raises(mi.errors.ArgumentError, match="shape must be None, an int or a sequence of ints"):
        prior.sample((2.5,))
    assert float(prior.mean) == 0.0
    uniform = mi.UniformPrior(-1.0, 3.0)
    assert float(uniform.mean) == 1.0 and float(uniform.variance) == pytest.approx(16 / 12)
    for call, what in (
        (lambda: prior.cdf(torch.zeros(2)), "cdf"),
        (lambda: prior.expand((3,)), "expand"),
        (lambda: mi.GaussianPrior(0.0, 1.0, -1.0, 1.0).mean, "mean of a truncated prior"),
        (lambda: prior.entropy(), "entropy"),
    ):
        with pytest.raises(NotImplementedError, match=f"GaussianPrior does not implement {what}"):
            call()
    assert float(prior([0.0, 1.0])) == pytest.approx(float(prior(torch.tensor([0.0, 1.0], dtype=torch.float64))))


def test_a_zero_dim_integer_tensor_is_a_block_count():
    kernel = mi.inference.EllipticalSlice(blocks=torch.tensor(2))
    from torch_mapirl.inference._elliptical import check_blocks

    assert check_blocks(kernel.blocks, 4) == 2
    with pytest.raises(mi.errors.ArgumentError, match="blocks must be None, an int or a partition"):
        check_blocks(torch.tensor(2.0), 4)


def test_study_entry_points_refuse_a_single_task_and_one_pass_iterators(tmp_path):
    tasks = studies.grid_tasks(str(tmp_path), "m:f", {"a": np.array([1, 2])})  # a NumPy array of values is fine
    assert len(tasks) == 2
    with pytest.raises(mi.errors.ArgumentError, match=r"got one Task \(pass \[task\]\)"):
        studies.run_tasks(tasks[0])
    with pytest.raises(mi.errors.ArgumentError, match="grid\\['a'\\] must be a list or tuple of values; got generator"):
        studies.grid_tasks(str(tmp_path), "m:f", {"a": (x for x in [1, 2])})
    with pytest.raises(mi.errors.ArgumentError, match="grid must be a dict of argument name -> values; got list"):
        studies.grid_tasks(str(tmp_path), "m:f", [("a", [1])])


def test_train_refuses_a_bad_flag_before_it_writes_anything(tmp_path):
    out = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "train.py"), "--log-dir", str(tmp_path / "runs"), "--lr", "nan"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert out.returncode == 2 and "argument --lr: expected a finite number > 0; got nan" in out.stderr
    assert not (tmp_path / "runs").exists()


def test_a_reward_model_whose_forward_needs_inputs_is_refused_at_construction():
    mdp = random_mdp(4, 2, num_features=2)
    likelihood = mi.BoltzmannLikelihood(mdp, mi.Demonstrations([[0, 1]], [[0, 1]]))
    with pytest.raises(mi.errors.ArgumentError, match=r"forward\(\) takes no arguments .* Sequential.forward needs"):
        mi.LogPosterior(torch.nn.Sequential(torch.nn.Linear(2, 1)), None, likelihood)


def test_result_files_and_paths_name_the_rule(tmp_path):
    with pytest.raises(mi.errors.ArgumentError, match="task path must name a result file"):
        studies.run_tasks([studies.Task("", "tests.studies._workers:square", {"x": 1})])
    path = tmp_path / "a.json"
    path.write_text("[1, 2]")
    with pytest.raises(mi.errors.FileFormatError, match="holds a JSON list; a result is a JSON object"):
        studies.read_results([str(path)])
    path.write_text('{"y": 4}')
    task = studies.Task(str(path), "tests.studies._workers:square", {"x": 2})
    assert studies.read_results([task]) == {str(path): {"y": 4}}  # a Task stands for its path


def test_gridworld_env_weights_must_be_numbers():
    import gymnasium as gym

    from torch_mapirl import envs

    env_id = next(i for i in sorted(envs.ENV_IDS) if "GridWorld" in i)
    with pytest.raises(mi.errors.ArgumentError, match="weights must be .* numbers, one per block feature"):
        gym.make(env_id, weights="abc")


def test_a_bad_table_entry_is_named_by_its_table_row():
    table = {"id": np.array([2, 1, 1]), "period": np.array([0, 0, 1]), "state": np.array([0, 1, 9]), "action": [0] * 3}
    demos = mi.Demonstrations.from_table(table)
    assert demos.table_rows.tolist() == [[1, 2], [0, -1]]  # sorted by unit: unit 1 (rows 1, 2), then unit 2
    mdp = random_mdp(5, 2)
    with pytest.raises(mi.errors.DemonstrationError, match=r"states\[0, 1\] \(table row 2\) = 9 is outside \[0, 5\)"):
        mi.BoltzmannLikelihood(mdp, demos)
    assert torch.equal(demos.to("cpu").table_rows, demos.table_rows)


@pytest.mark.parametrize("example", sorted(p.name for p in (ROOT / "examples").glob("*.py")))
def test_every_example_refuses_a_bad_number_in_its_parser(example, capsys):
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"example_{example[:-3]}", ROOT / "examples" / example)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    flag = {"ray_sweep.py": "--seeds", "sharp_posterior.py": "--chains"}.get(example, "--seed")
    with pytest.raises(SystemExit) as exit_info:
        module.main([flag, "-1"])
    assert exit_info.value.code == 2 and f"argument {flag}: expected an int >=" in capsys.readouterr().err
