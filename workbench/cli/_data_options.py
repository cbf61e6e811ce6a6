"""The dataset arguments shared by ``workbench identify`` and ``workbench fit``.

``DATA`` is one or more dataset files (several files are the experiments of one dataset, in
order); the options describe a CSV file that has no (or not all) ``# key: value`` header
lines, as :func:`workbench.data.load_dataset`'s keyword arguments do.
"""

from __future__ import annotations

import argparse

#: The exit codes of the commands that read a dataset (their ``--help`` epilog; docs/dataset.md).
EXIT_CODES = {
    0: "done (fit: every fit converged)",
    1: "fit only: a fit did not converge (stopped at its iteration limit, --max-iter, or stalled); the model is "
       "written and flagged, --json says which fit ('status', 'iteration_limit')",
    2: "bad input, or a step that cannot finish: the one-line message names the argument or the step and why "
       "(fit keeps the identified model beside --out when only the fit failed)",
}


class HelpFormatter(argparse.HelpFormatter):
    """argparse's formatter that keeps the lines of an ``exit codes:`` epilog (each wrapped on its own)."""

    def _fill_text(self, text, width, indent):
        if not text.startswith("exit codes:"):
            return super()._fill_text(text, width, indent)
        import textwrap

        return "\n".join(textwrap.fill(line, width, initial_indent=indent, subsequent_indent=indent + "     ")
                         for line in text.splitlines())


def exit_codes_epilog(codes=(0, 2)) -> str:
    """The ``--help`` epilog listing the exit codes ``codes`` of :data:`EXIT_CODES`."""
    return "exit codes:\n" + "\n".join(f"  {c}  {EXIT_CODES[c]}" for c in codes)


CSV_OPTIONS = ("fs", "period", "inputs", "outputs", "references", "r_entry", "open_loop")


def _names(text: str) -> list[str]:
    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"expected comma-separated column names, got {text!r}")
    return names


def sample_ranges(text: str) -> list:
    """``--samples``: ``START:STOP`` or several, comma-separated (either end may be left out); groups
    separated by ``/`` are the ranges of each experiment in turn.

    Examples
    --------
    >>> sample_ranges("8192:"), sample_ranges("400:8592,9000:17192")
    ([(8192, None)], [(400, 8592), (9000, 17192)])
    >>> sample_ranges("100:1100/250:1250")
    [[(100, 1100)], [(250, 1250)]]
    """
    groups = []
    for group in text.split("/"):
        out = []
        for part in group.split(","):
            lo, sep, hi = part.strip().partition(":")
            try:
                if not sep:
                    raise ValueError
                out.append((int(lo) if lo.strip() else None, int(hi) if hi.strip() else None))
            except ValueError:
                raise argparse.ArgumentTypeError(
                    f"expected START:STOP[,START:STOP...][/...] in samples, got {text!r}") from None
        groups.append(out)
    return groups[0] if len(groups) == 1 else groups


def _band(text: str) -> tuple[float, float]:
    lo, sep, hi = text.partition(":")
    try:
        band = (float(lo), float(hi))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LO:HI in Hz, got {text!r}") from None
    if not (sep and 0 <= band[0] < band[1]):
        raise argparse.ArgumentTypeError(f"expected LO:HI in Hz with 0 <= LO < HI, got {text!r}")
    return band


def add_data_arguments(p: argparse.ArgumentParser, *, required: bool = True) -> None:
    """``DATA...`` and the CSV options (``--open-loop``, ``--inputs``, ``--outputs``, ...)."""
    p.add_argument("data", metavar="DATA", nargs="+" if required else "*",
                   help="dataset file(s) (workbench.dataset/1: .npz, .mat or .csv); several files are the "
                        "experiments of one dataset, e.g. one CSV per input excited")
    p.add_argument("--samples", type=sample_ranges, default=None, metavar="START:STOP[,...]",
                   help="use these samples of each experiment (from 0; e.g. 8192: drops a transient first period "
                        "of 8192 samples); several ranges make each an experiment of its own, e.g. the "
                        "realizations of a multisine recorded one after the other, each after its lead-in; "
                        "groups separated by / are the ranges of each experiment (file) in turn")
    p.add_argument("--lines-hz", type=_band, default=None, dest="lines_hz", metavar="LO:HI",
                   help="use only the excited lines in this band (Hz) for the FRF (default: every excited line)")
    p.add_argument("--lines-snr", type=float, default=None, dest="lines_snr", metavar="RATIO",
                   help="a line is excited when the power of the excitation's period mean is RATIO times its "
                        "period-to-period noise floor (default 100, i.e. 20 dB; docs/dataset.md)")
    g = p.add_argument_group("CSV files (override their '# key: value' header lines; see docs/dataset.md)")
    g.add_argument("--open-loop", action="store_true", dest="open_loop",
                   help="open-loop data: no excitation columns, the input u is the excitation (r = u); "
                        "same as a '# open_loop: true' header line")
    g.add_argument("--inputs", type=_names, metavar="NAME,...", help="columns of the plant input u")
    g.add_argument("--outputs", type=_names, metavar="NAME,...", help="columns of the measured output y")
    g.add_argument("--references", type=_names, metavar="NAME,...",
                   help="columns of the excitation r (closed-loop data)")
    g.add_argument("--fs", type=float, metavar="HZ", help="sample rate in Hz (default: the header or the t column)")
    g.add_argument("--period", type=int, metavar="N",
                   help="samples per period of a periodic excitation (default: the file's, else detected from r "
                        "when it repeats, with the partial last period dropped; 0: not periodic)")
    g.add_argument("--r-entry", choices=("input", "reference"), dest="r_entry",
                   help="where r enters the loop: added at the plant input or at the setpoint")


def csv_options(args: argparse.Namespace) -> dict:
    """The CSV keyword arguments given on the command line (``None`` for those not given)."""
    return {k: getattr(args, k, None) for k in CSV_OPTIONS}


#: The key of the dataset's metadata that holds what loading decided (:func:`load`).
NOTES_KEY = "data_notes"


def data_notes(ds) -> list[str]:
    """What :func:`load` decided about the record (the detected period, a transient first period);
    none for ``ds = None`` (an FRF file given instead of a record)."""
    return [] if ds is None else list(ds.metadata.get(NOTES_KEY, []))


def load(args: argparse.Namespace):
    """The dataset of ``args.data`` (one file or several) with the CSV options applied, made ready
    for the periodic methods (:func:`workbench.periodicity.prepare_periodic`: the period detected
    when neither the file nor ``--period`` gives one, a transient first period detected); the
    notes are in ``metadata["data_notes"]`` (:func:`data_notes`)."""
    ds = _load_files(args)
    from ..periodicity import prepare_periodic

    ds, notes = prepare_periodic(ds, detect=getattr(args, "period", None) is None)
    if notes:
        ds = ds.replace(metadata={**ds.metadata, NOTES_KEY: data_notes(ds) + notes})
    return ds


def _load_files(args: argparse.Namespace):
    from ..data import load_dataset
    from ..errors import DatasetError

    kw = csv_options(args)
    paths = list(args.data)
    csv = [p for p in paths if str(p).lower().endswith(".csv")]
    given = [k for k, v in kw.items() if v not in (None, False)]
    if given and len(csv) != len(paths):
        raise DatasetError(f"--{given[0].replace('_', '-')}: applies to CSV files only, got "
                           f"{[p for p in paths if p not in csv]}")
    kw["open_loop"] = bool(kw["open_loop"])
    if not given:
        kw = {}
    ranges = getattr(args, "samples", None)
    if ranges is not None and kw.get("period") is not None:
        period, kw["period"] = kw["period"], 0  # the whole-period check applies to the samples kept
        ds = load_dataset(paths[0] if len(paths) == 1 else paths, **kw)
        return _with_lines(ds.samples(ranges, period=period), args)
    ds = load_dataset(paths[0] if len(paths) == 1 else paths, **kw)
    return _with_lines(ds if ranges is None else ds.samples(ranges), args)


def _with_lines(ds, args: argparse.Namespace):
    """``ds`` with ``--lines-hz`` / ``--lines-snr`` recorded for the FRF (:data:`workbench.frf.LINES_KEY`)."""
    from ..frf import LINES_KEY

    opts = {k: v for k, v in (("band_hz", getattr(args, "lines_hz", None)), ("snr", getattr(args, "lines_snr", None)))
            if v is not None}
    if not opts:
        return ds
    return ds.replace(metadata={**ds.metadata, LINES_KEY: {**ds.metadata.get(LINES_KEY, {}), **opts}})
