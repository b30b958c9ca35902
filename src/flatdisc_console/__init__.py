"""The ``flatdisc`` console script (``[project.scripts]`` in pyproject.toml).

A package of its own, outside :mod:`flatdisc`, so that importing it imports nothing else:
the import of flatdisc (SymPy, SciPy, matplotlib: seconds) happens inside :func:`main`,
where Ctrl-C is one line ``flatdisc: interrupted`` and exit code 130, not a traceback.
"""

from __future__ import annotations

import contextlib
import signal
import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    """``flatdisc.cli.main`` with a Ctrl-C during the imports caught."""
    try:
        from flatdisc.cli import main as cli_main

        code = cli_main(argv)
    except KeyboardInterrupt:
        print("flatdisc: interrupted", file=sys.stderr)
        code = 130
    # the command is over: a Ctrl-C during the interpreter's shutdown (which restores the
    # default handler) would otherwise end the process silently by the signal
    with contextlib.suppress(ValueError, OSError):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    return code
