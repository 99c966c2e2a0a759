"""The public names exist, and imports run only downwards (the layer table below)."""

from __future__ import annotations

import ast
import pathlib
import subprocess
import sys

import pytest

import torch_mapirl as mi

PACKAGE = pathlib.Path(mi.__file__).parent

PUBLIC = [
    "TabularMDP",
    "value_iteration",
    "policy_iteration",
    "policy_evaluation",
    "soft_value_iteration",
    "greedy_policy",
    "q_from_values",
    "state_occupancy",
    "state_action_occupancy",
    "Demonstrations",
    "SolveResult",
    "factorize",
    "factorize_policy",
    "MapIRLError",
    "MDPValidationError",
    "DemonstrationError",
    "SolverError",
    "NonFiniteError",
    "OptimalQ",
    "optimal_q",
    "LinearReward",
    "TabularReward",
    "UniformPrior",
    "GaussianPrior",
    "LaplacePrior",
    "BoltzmannLikelihood",
    "MaxEntLikelihood",
    "PolicyMatchingLikelihood",
    "ValueLikelihood",
    "GameLikelihood",
    "LogPosterior",
    "fit_map",
    "MAPResult",
    "TensorBoardLogger",
    "laplace",
    "LaplacePosterior",
    "sample_posterior",
    "PosteriorSamples",
    "NotPositiveDefiniteError",
    "FileFormatError",
    "NoMaximumWarning",
]


@pytest.mark.parametrize("name", PUBLIC)
def test_public_name_exists_and_is_documented(name):
    assert name in mi.__all__
    assert getattr(mi, name).__doc__


def test_metrics_and_envs_names():
    from torch_mapirl import envs

    for name in ("reward_error", "value_loss", "policy_disagreement"):
        assert getattr(mi.metrics, name).__doc__
    for name in ("gridworld_mdp", "chain_mdp", "to_tabular_mdp"):
        assert getattr(envs, name).__doc__


def test_error_hierarchy():
    assert issubclass(mi.MDPValidationError, ValueError) and issubclass(mi.MDPValidationError, mi.MapIRLError)
    assert issubclass(mi.DemonstrationError, ValueError) and issubclass(mi.SolverError, RuntimeError)
    assert issubclass(mi.MDPTypeError, TypeError)


def test_importing_the_core_does_not_import_gymnasium_tensorboard_or_pyro():
    code = (
        "import sys, torch_mapirl; "
        "print(any(m.split('.')[0] in ('gymnasium', 'tensorboard', 'pyro') for m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# layer of each module; a module may import only its own layer or lower ones
LAYERS = {
    "errors": 0,
    "arguments": 0,
    "mdp": 0,
    "truncated": 0,
    "atomic": 0,
    "reading": 0,
    "parent_watch": 0,
    "pictures": 0,
    "demonstrations": 1,
    "data": 1,
    "rewards": 1,
    "solve": 1,
    "region_cache": 1,
    "adjoint": 1,
    "priors": 2,
    "likelihoods": 2,
    "posterior": 3,
    "map": 4,
    "fitting": 4,
    "metrics": 4,
    "logger": 4,
    "projected": 4,
    "baselines": 5,
    "envs": 5,
    "inference": 5,
    "experiments": 6,
}
CONFINED = {
    "gymnasium": ("envs",),
    "tensorboard": ("logger",),
    "pyro": ("inference",),
    # scipy's well-kept routines: sparse LU, HiGHS, and SLSQP for the certificate's min-norm QP
    "scipy": ("mdp/linalg.py", "baselines/lp_irl.py", "fitting/hull.py"),
    "pebble": ("experiments/backends/processes.py",),
    "ray": ("experiments/backends/ray_cluster.py",),
    "arviz_base": ("inference/samples.py",),
}


def _imports(path: pathlib.Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            yield node.module


def test_import_direction_and_third_party_confinement():
    problems = []
    for path in PACKAGE.rglob("*.py"):
        relative = path.relative_to(PACKAGE).as_posix()
        top = relative.split("/")[0].removesuffix(".py")
        if top == "__init__":
            continue
        layer = LAYERS[top]
        for module in _imports(path):
            parts = module.split(".")
            if parts[0] == "torch_mapirl" and len(parts) > 1:
                target = LAYERS[parts[1]]
                if target > layer:
                    problems.append(f"{relative} (layer {layer}) imports {module} (layer {target})")
            if relative == "map.py" and module.startswith("torch_mapirl.logger"):
                problems.append("map.py imports logger: logging must stay a callback")
            for package, allowed in CONFINED.items():
                if parts[0] == package and not any(relative.startswith(a) for a in allowed):
                    problems.append(f"{relative} imports {package}")
    assert not problems, "\n".join(problems)


def test_no_module_imports_a_private_name_from_another():
    """Rooms meet at public seams: no ``from x import _y`` and no ``import x._y`` inside the package."""
    problems = []
    for path in PACKAGE.rglob("*.py"):
        relative = path.relative_to(PACKAGE).as_posix()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("torch_mapirl"):
                private = [p for p in node.module.split(".") if p.startswith("_")]
                private += [a.name for a in node.names if a.name.startswith("_")]
            elif isinstance(node, ast.Import):
                private = [
                    p
                    for a in node.names
                    if a.name.startswith("torch_mapirl")
                    for p in a.name.split(".")
                    if p.startswith("_")
                ]
            else:
                continue
            if private:
                problems.append(f"{relative}:{node.lineno} imports private {private}")
    assert not problems, "\n".join(problems)


def test_no_source_file_passes_400_lines():
    long = {
        path.relative_to(PACKAGE).as_posix(): n
        for path in PACKAGE.rglob("*.py")
        if (n := len(path.read_text().splitlines())) > 400
    }
    assert not long, long
