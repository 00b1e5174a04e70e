"""``python -m compliant_ilc``: the command line (:mod:`compliant_ilc.cli`)."""

import sys

try:
    from .cli import console
except KeyboardInterrupt:  # pragma: no cover - Ctrl-C while the command line itself is imported
    sys.stderr.write("compliant-ilc: interrupted\n")
    sys.exit(130)

if __name__ == "__main__":  # pragma: no cover
    console()
