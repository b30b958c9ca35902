"""The ``flatdisc`` console script (``[project.scripts]`` in pyproject.toml).

A package of its own, outside :mod:`flatdisc`, so that importing it imports nothing else:
the import of flatdisc (SymPy, SciPy, matplotlib: seconds) happens inside :func:`main`,
where Ctrl-C is one line ``flatdisc: interrupted`` and exit code 130, not a traceback.
"""

from __future__ import annotations

import sys

TYPE_CHECKING = False  # typing.TYPE_CHECKING without importing typing (start-up of --version)
if TYPE_CHECKING:
    from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    """``flatdisc.cli.main`` with a Ctrl-C during the imports caught. ``flatdisc --version``
    is answered here, without importing the command line (argparse, the bundled examples'
    resources: tens of milliseconds, several times Python's own start-up)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if [a for a in args if a != "--debug"] == ["--version"]:
        from flatdisc import __version__

        print(f"flatdisc {__version__}")
        return 0
    import contextlib
    import signal

    interrupted: list[bool] = []

    def on_sigint(signum: int, frame: object) -> None:
        # Python's own behaviour (raise KeyboardInterrupt), remembering that it happened: an
        # interrupt inside an extension module's import can surface as an ImportError instead
        interrupted.append(True)
        raise KeyboardInterrupt

    with contextlib.suppress(ValueError, OSError):
        signal.signal(signal.SIGINT, on_sigint)
    try:
        from flatdisc.cli import main as cli_main

        code = cli_main(argv)
    except KeyboardInterrupt:
        print("flatdisc: interrupted", file=sys.stderr)
        code = 130
    except Exception:
        if not interrupted:
            raise
        print("flatdisc: interrupted", file=sys.stderr)
        code = 130
    if code == 130:
        interrupt_handled()
    # the command is over: a Ctrl-C during the interpreter's shutdown (which restores the
    # default handler) would otherwise end the process silently by the signal
    with contextlib.suppress(ValueError, OSError):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    if argv is None:  # the console script itself (not a caller's in-process main([...]))
        _exit_now(code)
    return code


def _exit_now(code: int) -> None:
    """End the process at once with ``code``, without the interpreter's teardown (freeing
    every module of NumPy, SciPy, SymPy and matplotlib: 50–150 ms, longer than some
    commands): every file the command writes is complete and closed when it returns, and
    standard output and error are flushed here. Not where something still runs or waits for
    the end of the process: other threads, Dask (its cluster's clean-up), coverage
    measurement, or a stream that cannot be flushed (then the usual exit reports it)."""
    import os
    import threading

    if any(t is not threading.main_thread() and not t.daemon for t in threading.enumerate()):
        return
    if any(m in sys.modules for m in ("distributed", "coverage", "multiprocessing.pool")):
        return
    try:
        for stream in (sys.stdout, sys.stderr):
            if stream is not None:  # None: started with the descriptor closed
                stream.flush()
    except (OSError, ValueError, AttributeError):
        return
    os._exit(code)


def interrupt_handled() -> None:
    """Tell CPython that the KeyboardInterrupt was handled. An interrupt that passed through
    code run by ``PyRun_*`` (some imports do) sets ``_Py_UnhandledKeyboardInterrupt``, which
    is not cleared when the exception is caught later; at exit CPython then kills itself
    with SIGINT (exit status -2 instead of 130)."""
    import contextlib

    with contextlib.suppress(Exception):
        import ctypes

        ctypes.c_int.in_dll(ctypes.pythonapi, "_Py_UnhandledKeyboardInterrupt").value = 0
