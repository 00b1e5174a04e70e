"""Write the API reference pages from the package's public names.

One page for the package (``compliant_ilc.__all__``) and one per public module of the
subpackages. Each object is documented once, on the first page of :data:`MODULES` that exports
it (the package first, then the most specific module); the other pages list it with a link.
"""

from __future__ import annotations

import importlib
import inspect
import pathlib

#: The documented modules, in the order that decides where an object is documented.
MODULES = (
    "compliant_ilc",
    "compliant_ilc.analysis.design",
    "compliant_ilc.analysis.identification.excited",
    "compliant_ilc.analysis.identification",
    "compliant_ilc.analysis",
    "compliant_ilc.ilc.spec",
    "compliant_ilc.ilc.phases",
    "compliant_ilc.ilc.defaults",
    "compliant_ilc.ilc",
    "compliant_ilc.simulate.engines",
    "compliant_ilc.simulate",
    "compliant_ilc.system",
    "compliant_ilc.model",
    "compliant_ilc.plots",
    "compliant_ilc.experiments.session",
    "compliant_ilc.experiments",
)

#: The order of the pages in the index.
PAGES = (
    "compliant_ilc",
    "compliant_ilc.model",
    "compliant_ilc.system",
    "compliant_ilc.simulate",
    "compliant_ilc.simulate.engines",
    "compliant_ilc.analysis",
    "compliant_ilc.analysis.design",
    "compliant_ilc.analysis.identification",
    "compliant_ilc.analysis.identification.excited",
    "compliant_ilc.ilc",
    "compliant_ilc.ilc.spec",
    "compliant_ilc.ilc.phases",
    "compliant_ilc.ilc.defaults",
    "compliant_ilc.plots",
    "compliant_ilc.experiments",
    "compliant_ilc.experiments.session",
)


def _module(name: str):
    # compliant_ilc.simulate is a function of the package; the subpackage is in sys.modules
    return importlib.import_module(name)


def public_names(mod) -> list[str]:
    """The module's ``__all__``, or the public names defined in it."""
    names = getattr(mod, "__all__", None)
    if names is None:
        names = [
            n
            for n, v in vars(mod).items()
            if not n.startswith("_") and getattr(v, "__module__", None) == mod.__name__ and not inspect.ismodule(v)
        ]
    return list(names)


def _directive(obj) -> str:
    if inspect.isclass(obj):
        return "autoclass"
    if callable(obj):
        return "autofunction"
    return "autodata"


def _key(obj, name: str):
    # constants of equal value are different names; functions and classes are their identity
    return id(obj) if (inspect.isclass(obj) or callable(obj)) else (name, id(obj))


def homes() -> dict:
    """Object key (:func:`_key`) -> the dotted name it is documented under."""
    home: dict = {}
    for modname in MODULES:
        mod = _module(modname)
        for name in public_names(mod):
            # the function compliant_ilc.simulate shares its name with the subpackage: it is
            # documented in the subpackage
            if f"{modname}.{name}" not in MODULES:
                home.setdefault(_key(getattr(mod, name), name), f"{modname}.{name}")
    return home


def plan() -> dict[str, list[tuple[str, str, str]]]:
    """Per module: (name, the target documented, directive or '' for a link)."""
    home = homes()
    pages: dict[str, list[tuple[str, str, str]]] = {}
    for modname in MODULES:
        mod = _module(modname)
        rows = []
        for name in public_names(mod):
            obj = getattr(mod, name)
            target = home[_key(obj, name)]
            rows.append((name, target, _directive(obj) if target == f"{modname}.{name}" else ""))
        pages[modname] = rows
    return pages


def _page(modname: str, rows) -> str:
    title = f"``{modname}``"
    out = [title, "=" * len(title), "", f".. automodule:: {modname}", "   :no-members:", ""]
    out += [".. autosummary::", ""]
    for _, target, _ in rows:
        # autosummary wants the current module's names relative to it
        out.append(f"   {target[len(modname) + 1 :]}" if target.startswith(modname + ".") else f"   ~{target}")
    out.append("")
    here = [(name, target, d) for name, target, d in rows if d]
    if here:
        out += ["Reference", "---------", ""]
        for _, target, d in here:
            out.append(f".. {d}:: {target}")
            if d == "autoclass":
                out.append("   :members:")
                out.append("   :show-inheritance:")
            out.append("")
    return "\n".join(out)


def write_api_pages(directory: pathlib.Path) -> None:
    """Write ``index.rst`` and one page per module into ``directory`` (only files that changed)."""
    directory.mkdir(parents=True, exist_ok=True)
    pages = plan()
    texts = {f"{m}.rst": _page(m, pages[m]) for m in PAGES}
    toc = "\n".join(f"   {m}" for m in PAGES)
    texts["index.rst"] = (
        "API reference\n=============\n\n"
        "The package ``compliant_ilc`` re-exports the public API (``compliant_ilc.__all__``; the names\n"
        "are imported on first access). The subpackages' public modules follow; an object is documented\n"
        "once, where it is first listed, and linked from the other pages.\n\n"
        f".. toctree::\n   :maxdepth: 1\n\n{toc}\n"
    )
    for fname, text in texts.items():
        path = directory / fname
        if not path.exists() or path.read_text() != text:
            path.write_text(text)


def _chain(dotted: str) -> list | None:
    """The objects along ``dotted`` (a name under ``compliant_ilc``), or None where it breaks."""
    parts = dotted.split(".")
    if parts[0] != "compliant_ilc":
        return None
    for i in range(len(parts), 0, -1):  # the longest importable module prefix
        try:
            objs = [importlib.import_module(".".join(parts[:i]))]
        except ImportError:
            continue
        for p in parts[i:]:
            try:
                objs.append(getattr(objs[-1], p))
            except AttributeError:
                return None
        return [None] * (i - 1) + objs
    return None


def canonical(dotted: str, home: dict) -> str | None:
    """The documented name of what ``dotted`` names: its own, or its owner's plus the rest."""
    objs = _chain(dotted)
    if objs is None:
        return None
    parts = dotted.split(".")
    for i in range(len(objs) - 1, -1, -1):
        obj = objs[i]
        if obj is None:
            continue
        if inspect.ismodule(obj):
            name = obj.__name__ if obj.__name__ in MODULES else None
        else:
            name = home.get(_key(obj, parts[i]))
        if name is not None:
            return ".".join([name, *parts[i + 1 :]])
    return None
