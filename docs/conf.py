"""Sphinx configuration of the compliant-ilc documentation.

Build with ``python -m sphinx -W -b html docs docs/_build/html``. The API pages (``docs/api/``)
are written at the start of the build from the package's public names; the gallery
(``docs/examples/``) runs at build time.
"""

from __future__ import annotations

import os
import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "src"))  # document this tree, not an installed copy
sys.path.insert(0, str(HERE))
os.environ.setdefault("MPLBACKEND", "Agg")

from _apigen import canonical, homes, write_api_pages  # noqa: E402
from _cligen import write_cli_page  # noqa: E402

import compliant_ilc  # noqa: E402

project = "compliant-ilc"
author = "compliant-ilc contributors"
copyright = "2026, compliant-ilc contributors"
release = compliant_ilc.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
    "myst_parser",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "auto_examples/*.ipynb", "auto_examples/*.py", "examples/README.rst"]
templates_path: list[str] = []

# every cross-reference must resolve (the resolver below maps re-exported names)
nitpicky = True

# API: signatures without annotations (the numpydoc sections carry the types)
autodoc_typehints = "none"
autodoc_member_order = "bysource"
autosummary_generate = False
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_attributes_as_param_list = True

myst_enable_extensions = ["dollarmath"]
myst_heading_anchors = 3

html_theme = "pydata_sphinx_theme"
html_title = f"compliant-ilc {release}"
html_theme_options = {"navigation_depth": 2, "show_toc_level": 2}
html_static_path: list[str] = []

sphinx_gallery_conf = {
    "examples_dirs": "examples",
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "within_subsection_order": "FileNameSortKey",
    "download_all_examples": False,
    "remove_config_comments": True,
    "show_memory": False,
    "image_scrapers": ("matplotlib",),
    "capture_repr": (),
}

write_api_pages(HERE / "api")
write_cli_page(HERE / "cli.rst")


_HOMES: dict = {}


def _resolve_reexported(app, env, node, contnode):
    """Resolve a Python reference by what it names: docstrings name objects where they are
    defined (``compliant_ilc.ilc.loop.run_learning``) or relative to their module, and the API
    pages document each object once, where it is exported (``compliant_ilc.run_learning``)."""
    if node.get("refdomain") != "py":
        return None
    if not _HOMES:
        _HOMES.update(homes())
    target = node["reftarget"].lstrip(".~")
    modname, clsname = node.get("py:module") or "", node.get("py:class") or ""
    scopes = []
    # the docstring's own place: "path/to/module.py:docstring of compliant_ilc.x.y.Name"
    where = (node.source or "").rpartition("docstring of ")[2]
    if where.startswith("compliant_ilc."):
        parts = where.split(".")
        scopes += [".".join(parts[:i]) for i in range(len(parts), 0, -1)]
    if modname:
        parts = modname.split(".")
        if clsname:
            scopes.append(f"{modname}.{clsname}")
        scopes += [".".join(parts[:i]) for i in range(len(parts), 0, -1)]
    candidates = [target] + [f"{s}.{target}" for s in scopes] + [f"compliant_ilc.{target}"]
    py = env.get_domain("py")
    for cand in candidates:
        name = canonical(cand, _HOMES)
        if name is not None and name in py.objects:
            return py.resolve_xref(env, node["refdoc"], app.builder, node["reftype"], name, node, contnode)
    return None


def _public_bases(app, name, obj, options, bases):
    """Show only public base classes (``Bases: ...``); private helpers are not documented."""
    bases[:] = [b for b in bases if "._" not in getattr(b, "__module__", "") or b.__module__ == "builtins"]


def setup(app):
    app.connect("missing-reference", _resolve_reexported)
    app.connect("autodoc-process-bases", _public_bases)
