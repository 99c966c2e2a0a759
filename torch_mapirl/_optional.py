"""Optional dependencies, imported when first needed, with the ``pip install`` line when missing.

``import torch_mapirl`` needs only torch, NumPy, SciPy (and gymnasium, TensorBoard for
``envs`` and the logger). NUTS and the chain diagnostics need Pyro (the ``mcmc`` extra), the
processes backend of a study Pebble (``studies``), the Ray backend Ray (``ray``).
"""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["require"]

#: extra -> the distribution it installs
EXTRAS = {"mcmc": "pyro-ppl", "studies": "pebble", "ray": "ray", "arviz": "arviz-base"}


def require(module: str, extra: str, purpose: str) -> ModuleType:
    """Import ``module`` of an optional extra, or say which extra to install.

    Args:
        module: Dotted module name, e.g. ``"pyro.infer.mcmc"``.
        extra: The extra of torch_mapirl that installs it (a key of ``EXTRAS``).
        purpose: What needs it, in words, e.g. ``"sample_posterior (NUTS)"``.

    Returns:
        The module.

    Raises:
        ImportError: It is not installed; the message gives the ``pip install`` line.
    """
    try:
        return importlib.import_module(module)
    except ImportError as error:
        if error.name is not None and module.split(".")[0] != error.name.split(".")[0]:
            raise  # the extra is there but something it imports is broken: show that, not advice
        raise ImportError(
            f"{purpose} needs {EXTRAS[extra]}, which is not installed: pip install 'torch_mapirl[{extra}]'"
        ) from None
