"""Benchmarks of the workbench against peer libraries.

``python -m bench.run`` (``make bench``) runs the identification benchmark: the workbench's
closed-loop ORT identification side by side with SIPPY (N4SID, MOESP, CVA, PARSIM-K) and
nfoursid on the same datasets; then the structured-fit benchmark: ORT, its modal conversion
and the two CasADi modal fits scored against the true stage, next to those peers
(``--only fit`` runs just this part). Results go to ``bench/results/identification.json`` and
``bench/results/fit.json``; the tables in ``docs/benchmarks.md`` are generated from them.

The peers are optional (the ``bench`` extra of ``pyproject.toml``) and are imported only here,
never by ``workbench`` itself.

Modules
-------
datasets
    The benchmark datasets (simulated closed-loop stage experiments, the DaISy robot arm) and
    the single records handed to the open-loop peers.
workbench_experiments
    The same datasets made with ``workbench.experiment`` (used whenever it is importable).
methods
    One adapter per identification method and the isolated worker that times it.
metrics
    Mode, frequency-response and simulation-fit errors of an identified model.
identification
    The benchmark itself: every method on every dataset, collected into one JSON document.
report
    Markdown tables from the JSON document.
fit
    The structured-fit benchmark (in-process) and its Markdown section.
"""
