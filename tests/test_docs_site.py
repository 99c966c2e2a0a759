"""The API reference is complete and the documentation site builds in strict mode.

(a) Every public name — in ``torch_mapirl.__all__`` and in the ``__all__`` of every public
submodule (no path component starting with ``_``) — is documented: functions, classes and the
public methods of public classes carry a non-empty docstring. (b) ``mkdocs build --strict``
succeeds (griffe's docstring warnings and broken links fail it), when MkDocs is installed
(``pip install -e ".[docs]"``). (c) The built site, opened in headless Chromium as a reader
opens it (offline, from files), shows rendered math and no raw LaTeX or reST role on the home,
math and an API page.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import inspect
import os
import pathlib
import pkgutil
import re
import shutil
import subprocess
import sys

import pytest

import torch_mapirl

ROOT = pathlib.Path(__file__).resolve().parents[1]
# Packages an optional extra brings; a module that needs one at import time is skipped without it.
OPTIONAL = {"matplotlib", "tqdm", "ray"}


def _public_modules():
    """``torch_mapirl`` and every submodule without a private path component, imported."""
    modules, skipped = [torch_mapirl], []
    for info in pkgutil.walk_packages(torch_mapirl.__path__, "torch_mapirl."):
        if any(part.startswith("_") for part in info.name.split(".")):
            continue
        try:
            modules.append(importlib.import_module(info.name))
        except ModuleNotFoundError as error:
            if (error.name or "").split(".")[0] not in OPTIONAL:
                raise
            skipped.append(info.name)
    return modules, skipped


def _has_docstring(obj) -> bool:
    """A real docstring (not the signature a dataclass writes when there is none)."""
    doc = (getattr(obj, "__doc__", None) or "").strip()
    if inspect.isclass(obj) and dataclasses.is_dataclass(obj) and doc.startswith(f"{obj.__name__}("):
        return "\n" in doc or not doc.endswith(")")
    return bool(doc)


def _public_methods(cls):
    """``(name, function)`` of the public methods and properties a class defines itself."""
    for name, member in vars(cls).items():
        if name.startswith("_"):
            continue
        if isinstance(member, (staticmethod, classmethod)):
            member = member.__func__
        elif isinstance(member, property):
            member = member.fget
        if inspect.isfunction(member):
            yield name, member


def _undocumented(module) -> list[str]:
    """The public names of ``module`` (and methods of its public classes) without a docstring."""
    missing = []
    for name in getattr(module, "__all__", ()):
        obj = getattr(module, name)
        where = f"{module.__name__}.{name}"
        if inspect.ismodule(obj):
            if not _has_docstring(obj):
                missing.append(f"{where} (module)")
            continue
        if not (inspect.isclass(obj) or inspect.isroutine(obj)):
            continue  # constants and instances carry no docstring of their own
        if not _has_docstring(obj):
            missing.append(where)
        if inspect.isclass(obj) and obj.__module__.startswith("torch_mapirl"):
            missing += [
                f"{where}.{method}" for method, function in _public_methods(obj) if not _has_docstring(function)
            ]
    return missing


def test_every_public_name_is_documented():
    modules, _ = _public_modules()
    assert len(modules) > 10, [m.__name__ for m in modules]
    missing = sorted({entry for module in modules for entry in _undocumented(module)})
    assert not missing, "public names without a docstring:\n" + "\n".join(missing)


def test_the_documentation_pages_exist():
    config = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    for page in ("index.md", "guide.md", "math.md", "results.md", "benchmarks.md", "api/index.md"):
        assert (ROOT / "docs" / page).is_file(), page
        assert page in config, f"mkdocs.yml's nav does not list {page}"
    assert "strict: true" in config


@pytest.fixture(scope="module")
def built_site(tmp_path_factory):
    """``mkdocs build --strict`` into a temporary folder: ``(returncode, output, root of the site)``."""
    if importlib.util.find_spec("mkdocs") is None:
        pytest.skip('mkdocs is installed by the docs extra: pip install -e ".[docs]"')
    site = tmp_path_factory.mktemp("docs") / "site"
    result = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
        timeout=600,
    )
    return result.returncode, result.stdout + result.stderr, site


@pytest.mark.slow
def test_mkdocs_build_is_strict_clean(built_site):
    returncode, output, site = built_site
    assert returncode == 0, output
    tmp_path = site.parent
    assert (tmp_path / "site" / "api" / "index.html").is_file()
    assert (tmp_path / "site" / "math" / "index.html").is_file()
    # the math renders offline: MathJax and its fonts are served with the site, no page loads a remote script
    mathjax = tmp_path / "site" / "javascripts" / "mathjax"
    assert (mathjax / "tex-mml-chtml.js").is_file() and (mathjax / "LICENSE").is_file()
    assert (mathjax / "output" / "chtml" / "fonts" / "woff-v2" / "MathJax_Main-Regular.woff").is_file()
    remote = [
        str(page.relative_to(tmp_path / "site"))
        for page in (tmp_path / "site").rglob("*.html")
        if re.search(r'<script[^>]+src="(https?:)?//', page.read_text(encoding="utf-8"))
    ]
    assert not remote, remote[:5]
    math_page = (tmp_path / "site" / "math" / "index.html").read_text(encoding="utf-8")
    assert 'src="../javascripts/mathjax/tex-mml-chtml.js"' in math_page
    # what a reader sees: no raw reST role (the site renders mkdocstrings cross-references only)
    raw = re.compile(r":(func|class|meth|mod|attr|data|exc|obj):`")
    shown = [
        f"{page.relative_to(tmp_path / 'site')}: {match.group(0)}"
        for page in (tmp_path / "site" / "api").rglob("*.html")
        for match in raw.finditer(page.read_text(encoding="utf-8"))
    ]
    assert not shown, shown[:10]
    # the API pages document the public surface only: no object of a private module or private name
    private = re.compile(r'id="(torch_mapirl(?:\.\w+)*\._\w+[\w.]*)"')
    internals = sorted(
        {
            match.group(1)
            for page in (tmp_path / "site" / "api").rglob("*.html")
            for match in private.finditer(page.read_text(encoding="utf-8"))
        }
    )
    assert not internals, internals[:10]
    api = (tmp_path / "site" / "api" / "mdp" / "index.html").read_text(encoding="utf-8")
    assert 'id="torch_mapirl.mdp.policy_iteration"' in api and 'id="torch_mapirl.mdp.check_reward"' not in api


def test_docstrings_use_cross_references_not_rest_roles():
    """Mkdocstrings' Google style does not render ``:func:`x```; it showed raw on 260 places of the API pages."""
    raw = re.compile(r":(func|class|meth|mod|attr|data|exc|obj):`[^`]+`")
    found = [
        f"{path.relative_to(ROOT)}:{number}: {match.group(0)}"
        for path in (pathlib.Path(ROOT) / "torch_mapirl").rglob("*.py")
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        for match in raw.finditer(line)
    ]
    assert not found, f"write [`name`][] or [`name`][torch_mapirl.path] instead: {found[:10]}"


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


def _shown_text(dom: str) -> str:
    """The text a reader sees: the DOM without scripts, styles and tags."""
    import html

    body = re.sub(r"<(script|style)[^>]*>.*?</\1>", "", dom, flags=re.S)
    return html.unescape(re.sub(r"<[^>]+>", " ", body))


@pytest.mark.slow
@pytest.mark.parametrize("page", ["index.html", "math/index.html", "api/qstar/index.html"])
def test_the_site_renders_in_a_headless_browser_without_a_network(built_site, page, tmp_path):
    """Chromium opens the built files (file://, nothing remote) and runs MathJax; a reader sees no raw markup.

    ``.ci/run`` installs Debian's chromium and sets ``TORCH_MAPIRL_REQUIRE_BROWSER=1``, so there the
    test fails rather than skips without a browser.
    """
    returncode, output, site = built_site
    assert returncode == 0, output
    chromium = _chromium()
    if chromium is None:
        if os.environ.get("TORCH_MAPIRL_REQUIRE_BROWSER") == "1":
            pytest.fail("no chromium on the path, but TORCH_MAPIRL_REQUIRE_BROWSER=1")
        pytest.skip("no headless browser (Debian: apt-get install chromium)")
    url = (site / page).as_uri()
    flags = ["--headless=new", "--no-sandbox", "--disable-gpu", "--virtual-time-budget=20000"]
    dom = subprocess.run(
        [chromium, *flags, "--dump-dom", url], capture_output=True, text=True, timeout=120, check=True
    ).stdout
    shot = tmp_path / "page.png"
    subprocess.run(
        [chromium, *flags, "--window-size=1280,1600", f"--screenshot={shot}", url],
        capture_output=True,
        timeout=120,
        check=True,
    )
    assert shot.stat().st_size > 20_000  # a rendered page, not a blank one
    raw_source = (site / page).read_text(encoding="utf-8")
    shown = _shown_text(dom)
    assert len(shown) > 500, shown[:200]
    assert "\\(" not in shown and "\\[" not in shown, "raw LaTeX delimiters are shown"
    assert not re.search(r":(func|class|meth|mod|attr|exc):`", shown), "a raw reST role is shown"
    if "\\(" in raw_source:  # a page with math: MathJax, served with the site, typeset it
        assert dom.count("<mjx-container") > 0
