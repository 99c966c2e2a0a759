"""The public names exist, and imports run only downwards (the layer table below)."""

from __future__ import annotations

import ast
import pathlib
import subprocess
import sys

import torch_mapirl as mi

PACKAGE = pathlib.Path(mi.__file__).parent

SUBPACKAGES = ("mdp", "qstar", "priors", "likelihoods", "fitting", "inference", "data", "baselines", "envs", "studies")
PUBLIC_MODULES = ("errors", "metrics")


def _public_surface():
    """``{path: object}`` for every name in the ``__all__`` of the package and its public rooms."""
    import importlib

    surface = {f"torch_mapirl.{name}": getattr(mi, name) for name in mi.__all__}
    for room in SUBPACKAGES + PUBLIC_MODULES:
        module = importlib.import_module(f"torch_mapirl.{room}")
        surface.update({f"torch_mapirl.{room}.{name}": getattr(module, name) for name in module.__all__})
    return surface


def test_the_top_level_is_small_and_every_public_name_is_documented():
    assert len(mi.__all__) <= 35, mi.__all__
    undocumented = [path for path, value in _public_surface().items() if callable(value) and not value.__doc__]
    assert not undocumented, undocumented


def test_one_name_per_concept():
    """An object public under two paths has one name (``mi.fit_map`` is ``mi.fitting.fit_map``)."""
    names = {}
    for path, value in _public_surface().items():
        if callable(value):
            names.setdefault(id(value), set()).add(path.rsplit(".", 1)[1])
    assert all(len(n) == 1 for n in names.values()), [n for n in names.values() if len(n) > 1]


def test_modules_below_a_subpackage_are_private():
    public = [
        path.relative_to(PACKAGE).as_posix()
        for path in PACKAGE.rglob("*.py")
        if len(path.relative_to(PACKAGE).parts) > 1
        and path.name != "__init__.py"
        and not any(part.startswith("_") for part in path.relative_to(PACKAGE).parts)
    ]
    assert not public, public


def test_errors_live_under_errors_only():
    assert not [name for name in mi.__all__ if name.endswith(("Error", "Warning"))]
    assert issubclass(mi.errors.ArgumentError, mi.errors.MapIRLError)


def test_metrics_and_envs_names():
    from torch_mapirl import envs

    for name in ("reward_error", "value_loss", "policy_disagreement"):
        assert getattr(mi.metrics, name).__doc__
    for name in ("gridworld_mdp", "chain_mdp", "to_tabular_mdp"):
        assert getattr(envs, name).__doc__


def test_error_hierarchy():
    assert issubclass(mi.errors.MDPValidationError, ValueError) and issubclass(
        mi.errors.MDPValidationError, mi.errors.MapIRLError
    )
    assert issubclass(mi.errors.DemonstrationError, ValueError) and issubclass(mi.errors.SolverError, RuntimeError)
    assert issubclass(mi.errors.MDPTypeError, TypeError)


def test_importing_the_core_loads_no_optional_or_heavy_dependency():
    """Gymnasium (envs), TensorBoard (the logger) and every extra load only when used."""
    optional = ("gymnasium", "tensorboard", "pyro", "pebble", "ray", "arviz_base", "matplotlib")
    code = f"import sys, torch_mapirl; print(sorted({{m.split('.')[0] for m in sys.modules}} & set({optional!r})))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


# layer of each module; a module may import only its own layer or lower ones
LAYERS = {
    "errors": 0,
    "_optional": 0,
    "_caller": 0,
    "_arguments": 0,
    "_checking": 0,
    "mdp": 0,
    "_atomic": 0,
    "_reading": 0,
    "_parent_watch": 0,
    "_pictures": 0,
    "data": 1,
    "_rewards": 1,
    "qstar": 1,
    "priors": 2,
    "likelihoods": 2,
    "_posterior": 3,
    "_piece_forms": 3,
    "_evaluation": 3,
    "fitting": 4,
    "metrics": 4,
    "baselines": 5,
    "envs": 5,
    "inference": 5,
    "estimation": 5,
    "studies": 6,
}
CONFINED = {
    "gymnasium": ("envs",),
    "tensorboard": ("fitting/_logger.py",),
    "pyro": ("inference",),
    # scipy's well-kept routines: sparse LU, HiGHS, and SLSQP for the certificate's min-norm QP
    "scipy": ("mdp/_sparse_lu.py", "baselines/_lp_irl.py", "fitting/_hull.py"),
    "pebble": ("studies/_backends/processes.py",),
    "ray": ("studies/_backends/ray_cluster.py",),
    "arviz_base": ("inference/_samples.py",),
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
            if relative == "map.py" and module.startswith("torch_mapirl.fitting._logger"):
                problems.append("map.py imports logger: logging must stay a callback")
            for package, allowed in CONFINED.items():
                if parts[0] == package and not any(relative.startswith(a) for a in allowed):
                    problems.append(f"{relative} imports {package}")
    assert not problems, "\n".join(problems)


def _room(relative: str) -> str:
    """The subpackage (or top-level module) a file belongs to."""
    return relative.split("/")[0].removesuffix(".py")


def _private_reach(node, own_room: str) -> list[str]:
    """Private parts of another room that an import reaches into (none for shared ``torch_mapirl._x``)."""
    if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("torch_mapirl"):
        modules, names = [node.module], [a.name for a in node.names]
    elif isinstance(node, ast.Import):
        modules, names = [a.name for a in node.names if a.name.startswith("torch_mapirl")], []
    else:
        return []
    reached = []
    for module in modules:
        parts = module.split(".")[1:]
        if not parts or parts[0].startswith("_") or parts[0] == own_room:
            continue  # the package's shared private modules, or the importer's own room
        reached += [p for p in parts[1:] if p.startswith("_")]
        reached += [n for n in names if n.startswith("_")]
    return reached


def test_no_room_reaches_into_another_rooms_private_parts():
    """Private modules are free inside their subpackage; other rooms meet at its ``__init__``."""
    problems = []
    for path in PACKAGE.rglob("*.py"):
        relative = path.relative_to(PACKAGE).as_posix()
        for node in ast.walk(ast.parse(path.read_text())):
            if private := _private_reach(node, _room(relative)):
                problems.append(f"{relative}:{node.lineno} imports private {private}")
    assert not problems, "\n".join(problems)


def test_no_source_file_passes_400_lines():
    long = {
        path.relative_to(PACKAGE).as_posix(): n
        for path in PACKAGE.rglob("*.py")
        if (n := len(path.read_text().splitlines())) > 400
    }
    assert not long, long


def test_the_harness_scripts_examples_and_benchmarks_use_only_the_public_api():
    """Outside the package, code imports torch_mapirl's public rooms, never a private module."""
    root = PACKAGE.parent
    problems = []
    for folder in ("mapirl_paper", "scripts", "examples", "benchmarks"):
        for path in (root / folder).rglob("*.py"):
            for module in _imports(path):
                parts = module.split(".")
                if parts[0] == "torch_mapirl" and any(part.startswith("_") for part in parts[1:]):
                    problems.append(f"{path.relative_to(root)} imports {module}")
    assert not problems, "\n".join(problems)
