"""The ``workbench`` command: one sub-command per module in this package.

Each ``workbench/cli/<name>.py`` defines ``register(subparsers)``, which adds its parser and
sets ``func(args) -> int``. Errors the user can cause (:class:`WorkbenchError`) print one
line and exit with status 2.

The command runs its linear algebra single-threaded (:func:`single_threaded_blas`) unless one
of :data:`THREAD_VARIABLES` is set in the environment: the workbench does many small dense
factorizations, for which a multi-threaded BLAS spends more time synchronizing its threads
than computing (ten times slower and more on a busy machine).
"""

from __future__ import annotations

import argparse
import ctypes
import importlib
import os
import sys

from ..errors import WorkbenchError

COMMANDS = ("experiment", "excitation", "identify", "modal", "frf", "fit", "design", "validate", "export", "gap",
            "demo", "sweep")

#: Environment variables that set the thread count of a BLAS or OpenMP; when the user sets any
#: of them, the command leaves the threads alone.
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS",
                    "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")
_SETTERS = ("openblas_set_num_threads", "openblas_set_num_threads64_", "scipy_openblas_set_num_threads",
            "scipy_openblas_set_num_threads64_", "MKL_Set_Num_Threads", "bli_thread_set_num_threads")


def single_threaded_blas(environ=None) -> bool:
    """Run BLAS single-threaded unless the user chose a thread count (:data:`THREAD_VARIABLES`).

    Sets the variables to ``1`` (for libraries loaded later and for child processes) and calls
    the thread setter of every BLAS already loaded into the process (numpy's and scipy's
    OpenBLAS are loaded with the package). Returns whether it changed anything.
    """
    env = os.environ if environ is None else environ
    if any(env.get(name) for name in THREAD_VARIABLES):
        return False
    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env[name] = "1"
    if environ is None:
        for lib in _loaded_blas():
            for setter in _SETTERS:
                fn = getattr(lib, setter, None)
                if fn is not None:
                    fn(ctypes.c_int(1))
    return True


def _loaded_blas() -> list:
    """The BLAS shared libraries mapped into this process (Linux; elsewhere none)."""
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as fh:
            paths = {line.split()[-1] for line in fh if line.rstrip().endswith(".so") or ".so." in line}
    except OSError:
        return []
    libs = []
    keys = ("openblas", "mkl_rt", "blis")
    for path in sorted(p for p in paths if any(k in os.path.basename(p).lower() for k in keys)):
        try:
            libs.append(ctypes.CDLL(path))
        except OSError:
            continue
    return libs


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="workbench",
        description="Modal modeling and control design for precision motion systems.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"{__name__}.{name}":
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the ``workbench`` command (single-threaded BLAS unless the thread variables are set)."""
    single_threaded_blas()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except WorkbenchError as exc:
        print(f"workbench {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
