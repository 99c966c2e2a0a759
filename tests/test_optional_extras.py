"""Optional dependencies: each missing extra is named, with its pip line, by the entry point that needs it."""

from __future__ import annotations

import sys

import pytest
import torch

import torch_mapirl as mi
from tests.helpers import random_mdp
from torch_mapirl._optional import require
from torch_mapirl.studies import Task, run_tasks


def _hide(monkeypatch, *modules):
    for name in list(sys.modules):
        if name.split(".")[0] in modules:
            monkeypatch.delitem(sys.modules, name)
    for name in modules:
        monkeypatch.setitem(sys.modules, name, None)  # `import name` now fails as if not installed


def test_require_names_the_extra_and_the_pip_line(monkeypatch):
    _hide(monkeypatch, "pebble")
    with pytest.raises(
        ImportError, match=r"the processes backend needs pebble, .*pip install 'torch_mapirl\[studies\]'"
    ):
        require("pebble", "studies", "the processes backend")


def test_a_broken_dependency_of_an_installed_extra_is_not_reported_as_missing(monkeypatch):
    _hide(monkeypatch, "torch_mapirl_no_such_dependency")
    with pytest.raises(ImportError) as raised:
        require("tests._imports_a_missing_module", "mcmc", "x")
    assert "pip install" not in str(raised.value)


def test_sample_posterior_without_pyro_says_how_to_install_it(monkeypatch):
    _hide(monkeypatch, "pyro")
    mdp = random_mdp(4, 2, discount=0.9, generator=torch.Generator().manual_seed(0))
    demos = mi.Demonstrations([[0, 1]], [[0, 1]])
    posterior = mi.LogPosterior(
        mi.TabularReward(mdp.num_states), mi.GaussianPrior(0.0, 1.0), mi.BoltzmannLikelihood(mdp, demos)
    )
    with pytest.raises(ImportError, match=r"pip install 'torch_mapirl\[mcmc\]'"):
        mi.sample_posterior(posterior, 4, warmup_steps=2, generator=0)


def test_the_ray_backend_without_ray_says_how_to_install_it(monkeypatch, tmp_path):
    _hide(monkeypatch, "ray")
    with pytest.raises(ImportError, match=r"the Ray backend needs ray, .*pip install 'torch_mapirl\[ray\]'"):
        run_tasks([Task(str(tmp_path / "a.json"), "math:sqrt", {"x": 4.0})], backend="ray", processes=1)


def test_a_study_script_without_ray_prints_the_pip_line_not_a_traceback(monkeypatch, tmp_path):
    import argparse

    from torch_mapirl.studies import add_study_arguments, run_study

    _hide(monkeypatch, "ray")
    parser = argparse.ArgumentParser()
    add_study_arguments(parser, 1, "workers")
    with pytest.raises(SystemExit) as stopped:
        run_study([Task(str(tmp_path / "a.json"), "math:sqrt", {"x": 4.0})], parser.parse_args(["--backend", "ray"]))
    assert "pip install 'torch_mapirl[ray]'" in str(stopped.value.code)
