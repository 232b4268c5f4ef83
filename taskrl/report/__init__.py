"""Aggregate runs into learning-curve figures (PNG) and tables (markdown), like Fig 3.4."""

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
