"""The dataset arguments shared by ``workbench identify`` and ``workbench fit``.

``DATA`` is one or more dataset files (several files are the experiments of one dataset, in
order); the options describe a CSV file that has no (or not all) ``# key: value`` header
lines, as :func:`workbench.data.load_dataset`'s keyword arguments do.
"""

from __future__ import annotations

import argparse

CSV_OPTIONS = ("fs", "period", "inputs", "outputs", "references", "r_entry", "open_loop")


def _names(text: str) -> list[str]:
    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"expected comma-separated column names, got {text!r}")
    return names


def add_data_arguments(p: argparse.ArgumentParser, *, required: bool = True) -> None:
    """``DATA...`` and the CSV options (``--open-loop``, ``--inputs``, ``--outputs``, ...)."""
    p.add_argument("data", metavar="DATA", nargs="+" if required else "*",
                   help="dataset file(s) (workbench.dataset/1: .npz, .mat or .csv); several files are the "
                        "experiments of one dataset, e.g. one CSV per input excited")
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
    """What :func:`load` decided about the record (the detected period, a transient first period)."""
    return list(ds.metadata.get(NOTES_KEY, []))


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
    return load_dataset(paths[0] if len(paths) == 1 else paths, **kw)
