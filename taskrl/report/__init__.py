"""Aggregate runs into learning-curve figures (PNG) and tables (markdown), like Fig 3.4.

``taskrl.report.html`` (``taskrl report DIR... --html``): one self-contained HTML page per sweep
with bootstrap bands, IQM (``taskrl.report.stats``) and the theses' layouts and numbers
(``thesis_numbers.yaml``); imported on demand, as it needs scipy.
"""

from taskrl.report.curves import (
    RunCurve,
    aggregate,
    find_run_dirs,
    load_curves,
    plot_single_run,
    write_report,
)

__all__ = [
    "RunCurve", "aggregate", "find_run_dirs", "load_curves", "plot_single_run", "write_report",
]
