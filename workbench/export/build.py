"""Compile an exported controller with the system C compiler and run it on a recorded sequence.

:func:`run_exported` builds a small C harness around the exported files, feeds it the
recorded controller inputs (and, for the MPC, the feedforward windows), and returns the
outputs of the double and the float variant, the step flags and the wall time of every step
(``clock_gettime`` around each call; every sequence run ``repeats`` times after a reset, a
step's time the fastest of the repeats). What ``make test`` cross-checks and ``bench/`` times.
"""

from __future__ import annotations

import os
import struct
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..controllers.qp_native import find_compiler
from ..errors import ConfigError

__all__ = ["C_FLAGS", "find_compiler", "compile_check", "run_exported", "ExportRun", "Recording", "record_scan"]

#: The flags every exported file must compile with.
C_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic")

_HARNESS = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "{p}.h"

static double now(void) {{ struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }}

int main(int argc, char **argv)
{{
    FILE *fi, *fo;
    int hdr[5], n, nin, nout, nff, rep, k, j, r;
    double *y, *ff, *ud, *uf, *td, *tf, *flag, *xd, *xf;
    float yf[{P}_N_IN], uo[{P}_N_OUT], xo[{P}_N_STATES];
    if (argc < 3) return 2;
    fi = fopen(argv[1], "rb");
    if (!fi || fread(hdr, sizeof(int), 5, fi) != 5) return 3;
    n = hdr[0]; nin = hdr[1]; nout = hdr[2]; nff = hdr[3]; rep = hdr[4];
    if (nin != {P}_N_IN || nout != {P}_N_OUT) return 4;
    y = malloc(sizeof(double) * (size_t)n * nin); ff = malloc(sizeof(double) * ((size_t)n * nff + 1));
    ud = malloc(sizeof(double) * (size_t)n * nout); uf = malloc(sizeof(double) * (size_t)n * nout);
    td = malloc(sizeof(double) * (size_t)n); tf = malloc(sizeof(double) * (size_t)n);
    flag = malloc(sizeof(double) * (size_t)n);
    xd = malloc(sizeof(double) * (size_t)n * {P}_N_STATES); xf = malloc(sizeof(double) * (size_t)n * {P}_N_STATES);
    if (fread(y, sizeof(double), (size_t)n * nin, fi) != (size_t)n * nin) return 5;
    if (nff && fread(ff, sizeof(double), (size_t)n * nff, fi) != (size_t)n * nff) return 6;
    fclose(fi);
    for (k = 0; k < n; ++k) td[k] = tf[k] = 1e30;
    for (r = 0; r < rep; ++r) {{
        {p}_init();
        for (k = 0; k < n; ++k) {{
            double t0 = now(), t1;
            int f = {step_d};
            t1 = now();
            if (t1 - t0 < td[k]) td[k] = t1 - t0;
            flag[k] = f;
            {p}_state(xd + (size_t)k * {P}_N_STATES);
        }}
    }}
    for (r = 0; r < rep; ++r) {{
        {p}_init_f();
        for (k = 0; k < n; ++k) {{
            double t0, t1;
            for (j = 0; j < nin; ++j) yf[j] = (float)y[k * nin + j];
            t0 = now();
            {step_f};
            t1 = now();
            if (t1 - t0 < tf[k]) tf[k] = t1 - t0;
            for (j = 0; j < nout; ++j) uf[k * nout + j] = uo[j];
            {p}_state_f(xo);
            for (j = 0; j < {P}_N_STATES; ++j) xf[(size_t)k * {P}_N_STATES + j] = xo[j];
        }}
    }}
    fo = fopen(argv[2], "wb");
    if (!fo) return 7;
    fwrite(ud, sizeof(double), (size_t)n * nout, fo); fwrite(uf, sizeof(double), (size_t)n * nout, fo);
    fwrite(flag, sizeof(double), (size_t)n, fo); fwrite(td, sizeof(double), (size_t)n, fo);
    fwrite(tf, sizeof(double), (size_t)n, fo);
    fwrite(xd, sizeof(double), (size_t)n * {P}_N_STATES, fo); fwrite(xf, sizeof(double), (size_t)n * {P}_N_STATES, fo);
    fclose(fo);
    free(y); free(ff); free(ud); free(uf); free(td); free(tf); free(flag); free(xd); free(xf);
    return 0;
}}
"""


@dataclass(frozen=True, eq=False)
class ExportRun:
    """The outputs of an exported controller on a sequence: ``u`` (double), ``u_float``, the
    step flags (linear: 1 = saturated; MPC: 0 unconstrained, 1 QP solved, -1 fallback), the
    per-step wall times in seconds of both variants and the states after every step ``x``,
    ``x_float`` (``(n_samples, n_states)``, the exported state: ``P_state``)."""

    u: np.ndarray
    u_float: np.ndarray
    flags: np.ndarray
    times: np.ndarray
    times_float: np.ndarray
    x: np.ndarray
    x_float: np.ndarray


def _compiler() -> str:
    cc = find_compiler()
    if cc is None:
        raise ConfigError("compiler: expected a C compiler ($CC, cc or gcc) on PATH, found none")
    return cc


def compile_check(directory: str | os.PathLike, prefix: str, *, optimize: str = "-O2") -> None:
    """Compile ``DIR/PREFIX.c`` alone with :data:`C_FLAGS` (an object file; raises on any warning)."""
    d = Path(directory)
    out = Path(tempfile.mkdtemp(prefix="wb_cc_")) / f"{prefix}.o"
    r = subprocess.run([_compiler(), *C_FLAGS, optimize, "-c", str(d / f"{prefix}.c"), "-o", str(out)],
                       capture_output=True, text=True)
    if r.returncode:
        raise ConfigError(f"{d / (prefix + '.c')}: expected to compile with {' '.join(C_FLAGS)}, got\n{r.stderr}")


def run_exported(directory: str | os.PathLike, prefix: str, y: np.ndarray, *, ff: np.ndarray | None = None,
                 repeats: int = 1, optimize: tuple[str, ...] = ("-O2",), workdir=None) -> ExportRun:
    """Compile the exported controller in ``directory`` with a harness and run it on ``y``.

    Parameters
    ----------
    directory : path
        Holds ``PREFIX.c`` and ``PREFIX.h`` (:func:`workbench.export.export_c`).
    prefix : str
    y : ndarray (n_samples, n_in)
        The controller's inputs (``y - r``), one row per sample.
    ff : ndarray (n_samples, horizon + 1, m), optional
        MPC only: the feedforward ``r1[k .. k + N]`` of every sample.
    repeats : int
        Runs of the whole sequence (each after ``init``); a step's time is its fastest.
    optimize : tuple of str
        Optimisation flags (the cross-checks use ``-O2``; the benchmark may add ``-march=native``).
    workdir : path, optional
        Where the harness is built (default a new temporary directory); given again for the
        same export and flags, the harness built there is run again without compiling.
    """
    d = Path(directory)
    y = np.ascontiguousarray(y, float)
    if y.ndim != 2:
        raise ConfigError(f"y: expected shape (n_samples, n_in), got {y.shape}")
    n, nin = y.shape
    header = (d / f"{prefix}.h").read_text()
    nout = int(header.split(f"#define {prefix.upper()}_N_OUT ")[1].split()[0])
    mpc = f"{prefix}_step_ff(" in header
    nff = 0
    if mpc:
        ffa = np.zeros((n, 1, nout)) if ff is None else np.asarray(ff, float)
        if ffa.shape[0] != n or ffa.shape[2] != nout:
            raise ConfigError(f"ff: expected shape ({n}, horizon + 1, {nout}), got {ffa.shape}")
        horizon1 = int(header.split(f"#define {prefix.upper()}_HORIZON ")[1].split()[0]) + 1
        if ffa.shape[1] == 1:
            ffa = np.repeat(ffa, horizon1, axis=1)
        if ffa.shape[1] != horizon1:
            raise ConfigError(f"ff: expected {horizon1} feedforward samples per step, got {ffa.shape[1]}")
        nff = horizon1 * nout
        step_d = f"{prefix}_step_ff(y + (size_t)k * nin, ff + (size_t)k * nff, ud + (size_t)k * nout)"
        step_f = f"{prefix}_step_f(yf, uo)"
    else:
        step_d = f"{prefix}_step(y + (size_t)k * nin, ud + (size_t)k * nout)"
        step_f = f"{prefix}_step_f(yf, uo)"
    work = Path(workdir or tempfile.mkdtemp(prefix="wb_export_run_"))
    work.mkdir(parents=True, exist_ok=True)
    harness = work / "harness.c"
    text = _HARNESS.format(p=prefix, P=prefix.upper(), step_d=step_d, step_f=step_f)
    exe = work / "harness"
    sources = [d / f"{prefix}.c", d / f"{prefix}.h"]
    stamp = work / "harness.flags"
    key = " ".join([*C_FLAGS, *optimize, str(d)])
    fresh = (exe.is_file() and stamp.is_file() and stamp.read_text() == key and harness.is_file()
             and harness.read_text() == text and all(exe.stat().st_mtime >= p.stat().st_mtime for p in sources))
    if not fresh:           # a workdir given again with the same export: its harness is reused
        harness.write_text(text)
        cmd = [_compiler(), *C_FLAGS, *optimize, f"-I{d}", str(d / f"{prefix}.c"), str(harness), "-o", str(exe), "-lm"]
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode:
            raise ConfigError(f"{d / (prefix + '.c')}: expected to compile with {' '.join(C_FLAGS)}, got\n{r.stderr}")
        stamp.write_text(key)
    data = work / "in.bin"
    with open(data, "wb") as fh:
        fh.write(struct.pack("5i", n, nin, nout, nff, int(repeats)))
        fh.write(y.tobytes())
        if nff:
            fh.write(np.ascontiguousarray(ffa.reshape(n, nff)).tobytes())
    out = work / "out.bin"
    r = subprocess.run([str(exe), str(data), str(out)], capture_output=True, text=True)
    if r.returncode:
        raise ConfigError(f"harness: expected exit status 0, got {r.returncode} ({r.stderr.strip()})")
    raw = np.fromfile(out, dtype=float)
    k = n * nout
    ns = int(header.split(f"#define {prefix.upper()}_N_STATES ")[1].split()[0])
    o = 2 * k + 3 * n
    return ExportRun(u=raw[:k].reshape(n, nout), u_float=raw[k:2 * k].reshape(n, nout), flags=raw[2 * k:2 * k + n],
                     times=raw[2 * k + n:2 * k + 2 * n], times_float=raw[2 * k + 2 * n:o],
                     x=raw[o:o + n * ns].reshape(n, ns), x_float=raw[o + n * ns:o + 2 * n * ns].reshape(n, ns))


@dataclass(frozen=True, eq=False)
class Recording:
    """A recorded closed loop: the controller's inputs ``e`` (``y - r``), its outputs ``u``, the
    feedforward windows ``ff`` ``(n_samples, horizon + 1, m)`` (``r1[k .. k + N]``, the last
    value held; ``horizon`` 0 for a linear controller), its state array after every step ``x``
    ``(n_samples, n_states)`` and its final state object."""

    e: np.ndarray
    u: np.ndarray
    ff: np.ndarray
    x: np.ndarray
    state: object


def record_scan(controller, model, setpoint, *, stage=None, axis: int = 1) -> Recording:
    """Close ``controller`` on the simulated stage over ``setpoint`` (feedforward from ``model``'s
    rigid gain, the setpoint on ``axis``) and record what the controller read and wrote."""
    from ..servo import feedforward
    from ..stage import Stage

    fs = 1.0 / controller.dt
    r1 = feedforward(model, setpoint, axis)
    r2 = np.zeros((setpoint.n_samples, controller.n_inputs))
    r2[:, axis] = setpoint.p
    K = controller.with_feedforward(r1) if hasattr(controller, "with_feedforward") else controller
    sim = (stage or Stage()).simulator(fs, 1, 0)
    s, uc = K.reset(1), np.zeros((1, controller.n_outputs))
    E, U, X = [], [], []
    for k in range(setpoint.n_samples):
        y = sim.output()
        sim.step(uc + r1[k])
        e = y - r2[k]
        s, uc = K.step(s, e)
        E.append(e[0])
        U.append(uc[0].copy())
        X.append(np.array(getattr(s, "x", s))[0].copy())
    N = int(getattr(getattr(controller, "targets", None), "horizon", 0))
    pad = np.concatenate([r1, np.repeat(r1[-1:], N + 1, axis=0)])
    ff = np.stack([pad[k:k + N + 1] for k in range(setpoint.n_samples)])
    return Recording(e=np.array(E), u=np.array(U), ff=ff, x=np.array(X), state=s)
