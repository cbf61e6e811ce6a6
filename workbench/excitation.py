"""Periodic excitation signals: random-phase multisines and the orthogonal multi-experiment design.

A multisine with ``period`` samples at ``fs`` Hz has lines at multiples of ``fs / period``
(bin ``k`` is ``k fs / period`` Hz). The default grid is *random odd*: only odd bins in the
band are candidates, they are split into consecutive groups (default 4) and one line per
group, chosen at random, is left out. The left-out odd lines are *detection lines*: a
linear time-invariant system shows only noise there, while odd-order nonlinear distortion
(friction, saturation) appears as a level above the noise floor; the even bins, never
excited, do the same for even-order distortion.

The orthogonal multi-experiment design for ``m`` inputs uses ``m`` experiments: at every
excited line ``k``, experiment ``j`` drives input ``i`` with ``a_k(i) exp(j phi_k(i)) T[i, j]``
where ``T`` is a unitary (DFT or normalised Hadamard) matrix. The excitation matrix at a
line is ``diag(a e^{j phi}) T``, perfectly conditioned, so the MIMO FRF ``G = Y U^-1`` is
determined at every excited line from one set of experiments.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.linalg

from ._checks import integer
from .errors import ConfigError

__all__ = [
    "LineGrid",
    "GridKind",
    "line_grid",
    "multisine",
    "orthogonal_multisine",
    "rotation_matrix",
    "shape_amplitudes",
]

GridKind = Literal["random-odd", "odd", "full"]
Pattern = Literal["dft", "hadamard"]


@dataclass(frozen=True, eq=False)
class LineGrid:
    """The frequency lines of a periodic excitation.

    Attributes
    ----------
    fs : float
        Sample rate in Hz.
    period : int
        Samples per period; the line spacing is ``fs / period`` Hz.
    excited : ndarray of int
        Excited bins (line ``k`` is at ``k fs / period`` Hz), sorted.
    detection : ndarray of int
        Non-excited odd bins in the band (random-odd detection lines).
    even : ndarray of int
        Non-excited even bins in the band.
    """

    fs: float
    period: int
    excited: np.ndarray
    detection: np.ndarray
    even: np.ndarray

    @property
    def df(self) -> float:
        return self.fs / self.period

    @property
    def f_hz(self) -> np.ndarray:
        """Frequencies of the excited lines in Hz."""
        return self.excited * self.df


def _rng(rng) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


def line_grid(
    fs: float,
    period: int,
    band: tuple[float, float],
    kind: GridKind = "random-odd",
    *,
    group: int = 4,
    rng: np.random.Generator | int | None = None,
) -> LineGrid:
    """Choose the excited lines of a multisine in ``band`` (Hz, inclusive).

    Parameters
    ----------
    fs : float
        Sample rate in Hz.
    period : int
        Samples per period.
    band : (float, float)
        Lowest and highest excited frequency in Hz (``0 < f_lo <= f_hi < fs / 2``).
    kind : {"random-odd", "odd", "full"}
        ``random-odd`` (odd bins, one per ``group`` left out at random), ``odd`` (all odd
        bins) or ``full`` (every bin).
    group : int
        Group size of the random-odd grid (>= 2).
    rng : Generator or int, optional
        Chooses the left-out line of each group.

    Examples
    --------
    >>> g = line_grid(1000.0, 1000, (1.0, 40.0), rng=0)
    >>> bool(np.all(g.excited % 2 == 1)), g.excited.size, g.detection.size
    (True, 15, 5)
    """
    if not fs > 0:
        raise ConfigError(f"fs: expected a sample rate > 0 Hz, got {fs}")
    period = integer(period, "period", ConfigError, low=4)
    try:
        lo, hi = (float(b) for b in band)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"band: expected (f_lo, f_hi) in Hz, got {band!r}") from exc
    df = fs / period
    if not 0 < lo <= hi < fs / 2:
        raise ConfigError(f"band: expected 0 < f_lo <= f_hi < fs/2 = {fs / 2:g} Hz, got ({lo:g}, {hi:g})")
    k_lo = max(1, int(np.ceil(lo / df - 1e-9)))
    k_hi = int(np.floor(hi / df + 1e-9))
    k_hi = min(k_hi, (period - 1) // 2)
    bins = np.arange(k_lo, k_hi + 1)
    if kind not in ("random-odd", "odd", "full"):
        raise ConfigError(f"kind: expected 'random-odd', 'odd' or 'full', got {kind!r}")
    odd = bins[bins % 2 == 1]
    even = bins[bins % 2 == 0]
    if kind == "full":
        excited, detection, even_free = bins, np.zeros(0, int), np.zeros(0, int)
    elif kind == "odd":
        excited, detection, even_free = odd, np.zeros(0, int), even
    else:
        group = integer(group, "group", ConfigError, low=2)
        g = _rng(rng)
        keep = np.ones(odd.size, bool)
        for start in range(0, odd.size, int(group)):
            stop = min(start + int(group), odd.size)
            if stop - start == int(group):  # a partial last group stays fully excited
                keep[start + g.integers(stop - start)] = False
        excited, detection, even_free = odd[keep], odd[~keep], even
    if excited.size == 0:
        raise ConfigError(f"band: no line of the {df:g} Hz grid falls in ({lo:g}, {hi:g}) Hz for kind {kind!r}")
    return LineGrid(float(fs), period, excited.astype(int), detection.astype(int), even_free.astype(int))


def rotation_matrix(m: int, pattern: Pattern = "dft") -> np.ndarray:
    """A unitary ``m x m`` matrix whose columns rotate the phases of the ``m`` experiments.

    ``dft``: ``T[i, j] = exp(-2 pi j i j / m) / sqrt(m)``; ``hadamard``: a normalised
    Sylvester-Hadamard matrix (``m`` a power of two, real +-1 entries).
    """
    m = integer(m, "m", ConfigError, low=1)
    if pattern == "dft":
        i = np.arange(m)
        return np.exp(-2j * np.pi * np.outer(i, i) / m) / np.sqrt(m)
    if pattern == "hadamard":
        if m & (m - 1):
            raise ConfigError(f"pattern: 'hadamard' needs a power-of-two number of inputs, got {m}")
        return scipy.linalg.hadamard(m).astype(complex) / np.sqrt(m)
    raise ConfigError(f"pattern: expected 'dft' or 'hadamard', got {pattern!r}")


def shape_amplitudes(gain, max_ratio: float = 1e4) -> np.ndarray:
    """Line amplitudes that make the output level even: ``1 / gain``, bounded.

    Parameters
    ----------
    gain : array_like, shape (n_lines,)
        Magnitude from excitation to output at every line (e.g. the rms singular value of
        the closed-loop response).
    max_ratio : float
        Largest allowed ratio between the biggest and the smallest amplitude (the shape is
        clipped at ``max_ratio`` times its minimum), so anti-resonances or a rolled-off
        band do not get unbounded excitation.

    Returns
    -------
    ndarray, shape (n_lines,)
        Amplitudes normalised to a maximum of 1.
    """
    g = np.asarray(gain, dtype=float).reshape(-1)
    if g.size == 0 or not np.all(np.isfinite(g)) or np.any(g <= 0):
        raise ConfigError("gain: expected finite magnitudes > 0 at every line")
    if not max_ratio >= 1:
        raise ConfigError(f"max_ratio: expected a ratio >= 1, got {max_ratio}")
    a = 1.0 / g
    a = np.minimum(a, a.min() * max_ratio)
    return a / a.max()


def multisine(period: int, lines, amplitudes=None, phases=None, *,
              rng: np.random.Generator | int | None = None) -> np.ndarray:
    """One period of a multisine ``sum_k a_k cos(2 pi k n / period + phi_k)``.

    Parameters
    ----------
    period : int
        Samples per period.
    lines : array_like of int, shape (n_lines,)
        Bins ``k`` (``0 < k < period / 2``).
    amplitudes : array_like, shape (n_lines,) or (n_lines, n_channels), optional
        Line amplitudes (default 1). Complex values include a phase.
    phases : array_like, optional
        Phases in radians, broadcast like ``amplitudes``; uniform random (from ``rng``)
        when omitted.

    Returns
    -------
    ndarray, shape (period, n_channels)

    Examples
    --------
    >>> x = multisine(64, [3], [2.0], [0.0])
    >>> bool(np.allclose(x[:, 0], 2 * np.cos(2 * np.pi * 3 * np.arange(64) / 64)))
    True
    """
    lines = np.asarray(lines, dtype=int).reshape(-1)
    if lines.size == 0 or lines.min() < 1 or 2 * lines.max() >= period:
        raise ConfigError(f"lines: expected bins in [1, period/2) = [1, {period / 2:g}), got {lines.tolist()[:5]}...")
    a = np.ones(lines.size) if amplitudes is None else np.asarray(amplitudes)
    if a.ndim == 1:
        a = a[:, None]
    if a.shape[0] != lines.size:
        raise ConfigError(f"amplitudes: expected {lines.size} rows (one per line), got shape {a.shape}")
    if phases is None:
        phases = _rng(rng).uniform(0, 2 * np.pi, a.shape)
    ph = np.broadcast_to(np.asarray(phases, dtype=float).reshape(a.shape[0], -1), a.shape)
    X = np.zeros((period // 2 + 1, a.shape[1]), complex)
    X[lines] = 0.5 * period * a * np.exp(1j * ph)
    return np.fft.irfft(X, n=period, axis=0)


def orthogonal_multisine(
    grid: LineGrid,
    n_inputs: int,
    amplitudes=None,
    *,
    pattern: Pattern = "dft",
    rng: np.random.Generator | int | None = None,
) -> np.ndarray:
    """One period of the orthogonal multi-experiment multisine.

    Parameters
    ----------
    grid : LineGrid
        Excited lines.
    n_inputs : int
        Number of inputs ``m``; the design has ``m`` experiments.
    amplitudes : array_like, shape (n_lines,) or (n_lines, m), optional
        Line amplitudes (default 1); see :func:`shape_amplitudes`.
    pattern : {"dft", "hadamard"}
        Phase rotation between the experiments (:func:`rotation_matrix`).
    rng : Generator or int, optional
        Draws the random phases ``phi_k(i)``, shared by all experiments.

    Returns
    -------
    ndarray, shape (m, period, m)
        ``[experiment, sample, input]``. At every excited line the ``m x m`` matrix of the
        inputs' DFT coefficients over the experiments is ``period / 2 * diag(a e^{j phi}) T
        * sqrt(m)`` (well conditioned).
    """
    m = int(n_inputs)
    T = rotation_matrix(m, pattern) * np.sqrt(m)  # entries of modulus 1
    n_lines = grid.excited.size
    a = np.ones((n_lines, m)) if amplitudes is None else np.asarray(amplitudes, dtype=float)
    a = np.broadcast_to(a.reshape(n_lines, -1), (n_lines, m))
    phi = _rng(rng).uniform(0, 2 * np.pi, (n_lines, m))
    out = np.empty((m, grid.period, m))
    for j in range(m):
        out[j] = multisine(grid.period, grid.excited, a, phi + np.angle(T[:, j])[None, :])
    return out
