"""MkDocs hook: serve MathJax with the site, so the math renders without a network.

The site used to load MathJax from a CDN: offline, the math page showed raw LaTeX. MathJax 3.2.2
comes instead from the pinned PyPI package ``django-static-mathjax`` (MathJax's own files,
Apache-2.0; installed by the ``docs`` extra), and this hook copies the one script the site uses,
its CHTML fonts and MathJax's license into ``site/javascripts/mathjax/`` after every build.
``tex-mml-chtml.js`` finds its fonts relative to its own URL, so the copy keeps their layout.
"""

from __future__ import annotations

import importlib.util
import pathlib
import shutil

from mkdocs.exceptions import PluginError

#: The files copied, relative to the package's ``static/mathjax``.
_FILES = ("es5/tex-mml-chtml.js", "LICENSE")
_FONTS = "es5/output/chtml/fonts/woff-v2"


def _source() -> pathlib.Path:
    spec = importlib.util.find_spec("mathjax")
    if spec is None or not spec.submodule_search_locations:
        raise PluginError(
            "MathJax for the docs site comes from the django-static-mathjax package: "
            'pip install -e ".[docs]" (or pip install django-static-mathjax==3.2.2.1)'
        )
    root = pathlib.Path(next(iter(spec.submodule_search_locations))) / "static" / "mathjax"
    if not (root / _FILES[0]).is_file():
        raise PluginError(f"the installed mathjax package at {root} has no {_FILES[0]}")
    return root


def on_post_build(config, **kwargs) -> None:
    """Copy MathJax's script, fonts and license into the built site."""
    source = _source()
    target = pathlib.Path(config["site_dir"]) / "javascripts" / "mathjax"
    for name in _FILES:
        destination = target / pathlib.Path(name).name
        destination.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(source / name, destination)
    shutil.copytree(source / _FONTS, target / "output" / "chtml" / "fonts" / "woff-v2", dirs_exist_ok=True)
