"""Write the command-line reference (``cli.rst``) from the argument parser.

Each command's ``--help`` goes into the page verbatim: the parser's descriptions and epilogs are
laid out for a terminal (``RawDescriptionHelpFormatter``), so they are shown as they print.
"""

from __future__ import annotations

import argparse
import os
import pathlib

HEADER = """Command-line reference
======================

``compliant-ilc`` only parses its arguments and calls the public API (:doc:`api/index`); an
error is one line on stderr and exit status 2. This page is generated from the argument parser
(``compliant_ilc.cli.build_parser()``) when the documentation is built: each section is the
command's ``--help``.
"""


def _commands(parser: argparse.ArgumentParser, prog: str):
    yield prog, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _commands(sub, f"{prog} {name}")


def write_cli_page(path: pathlib.Path) -> None:
    """Write the page at ``path`` (only when its text changed)."""
    os.environ["COLUMNS"] = "100"  # the help's line width, the same on every machine
    from compliant_ilc.cli import build_parser

    out = [HEADER]
    for prog, parser in _commands(build_parser(), "compliant-ilc"):
        title = f"``{prog}``"
        text = parser.format_help().rstrip()
        out += [title, "-" * len(title), "", ".. code-block:: text", ""]
        out += [f"   {line}".rstrip() for line in text.splitlines()]
        out.append("")
    text = "\n".join(out)
    if not path.exists() or path.read_text() != text:
        path.write_text(text)
