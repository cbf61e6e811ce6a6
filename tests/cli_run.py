"""The ``workbench`` command run in-process, as the command-line tests use it."""

from __future__ import annotations

import contextlib
import io
import warnings

from workbench.cli import main


def run(*argv) -> tuple[int, str, str]:
    """``workbench ARGV...`` in this process: the exit code, standard output and standard error
    (warnings are the commands' business here: the tests read what the commands print)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()
