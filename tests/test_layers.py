"""The package's layers: subpackages import one way only, and no module grows past 900 lines."""

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1] / "src" / "compliant_ilc"

#: Bottom to top: a layer may import only the layers before it (the shared internal modules first).
ORDER = [
    "_checks",
    "_version",
    "_files",
    "_limits",
    "_progress",
    "_toml",
    "_jit",
    "model",
    "system",
    "plots",
    "simulate",
    "analysis",
    "ilc",
    "experiments",
    "__init__",
    "cli",
    "__main__",
]


def _layer(parts):
    return parts[1] if len(parts) > 1 else "__init__"


def _imports(path: pathlib.Path):
    """(line, imported layer) of every import of the package in ``path``, except annotation-only ones."""
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    package = parts[:-1] if parts[-1] != "__init__" else parts[:-1]
    if parts[-1] == "__init__":
        package = parts[:-1]
    tree = ast.parse(path.read_text())
    typing_only = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            typing_only |= {id(n) for b in node.body for n in ast.walk(b)}
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.ImportFrom):
            base = package[: len(package) - (node.level - 1)] if node.level else []
            mod = base + (node.module.split(".") if node.module else [])
            if mod == ["compliant_ilc"]:
                for a in node.names:
                    sub = (ROOT / a.name).is_dir() or (ROOT / f"{a.name}.py").exists()
                    yield node.lineno, _layer(mod + [a.name]) if sub else "__init__"
            elif mod and mod[0] == "compliant_ilc":
                yield node.lineno, _layer(mod)
        elif isinstance(node, ast.Import):
            for a in node.names:
                mod = a.name.split(".")
                if mod[0] == "compliant_ilc":
                    yield node.lineno, _layer(mod)


def test_every_subpackage_is_in_the_order():
    found = {
        p.name if p.is_dir() else p.stem
        for p in ROOT.iterdir()
        if not p.name.startswith(("__pycache__", ".")) and (p.is_dir() or p.suffix == ".py")
    }
    assert found <= set(ORDER), found - set(ORDER)


def test_imports_run_one_way():
    bad = []
    for path in sorted(ROOT.rglob("*.py")):
        me = _layer(list(path.relative_to(ROOT.parent).with_suffix("").parts))
        for line, other in _imports(path):
            if other != me and ORDER.index(other) > ORDER.index(me):
                bad.append(f"{path.relative_to(ROOT)}:{line} ({me}) imports {other}")
    assert not bad, "upward imports:\n" + "\n".join(bad)


def test_no_module_over_900_lines():
    long = [f"{p.relative_to(ROOT)}: {n}" for p in ROOT.rglob("*.py") if (n := p.read_text().count("\n")) > 900]
    assert not long, long
