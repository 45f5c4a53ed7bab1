"""``bag compare``: metrics of two or more bags side by side, optional overlay plot."""
from typing import Callable, Optional, Sequence

from flutter_sim.errors import InputError
from flutter_sim.bag.loop import LoopSeries, read_loop
from flutter_sim.bag.metrics import format_metrics_table, series_metrics
from flutter_sim.bag.plot import plot_histories


def compare_bags(paths: Sequence[str], plot_path: Optional[str] = None,
                 progress: Optional[Callable[[int], None]] = None, fast: bool = True) -> dict:
    """Metrics of each bag (one streaming pass each) and, if asked, the overlay plot.

    Returns
    -------
    dict
        ``bags``: list of :func:`flutter_sim.bag.metrics.series_metrics` results in the given
        order; ``table``: the side-by-side text; ``plot``: the PNG path or None.
    """
    if len(paths) < 2:
        raise InputError("compare needs at least two bags")
    return compare_series([read_loop(path, progress=progress, fast=fast) for path in paths], plot_path)


def compare_series(series: Sequence[LoopSeries], plot_path: Optional[str] = None) -> dict:
    """:func:`compare_bags` on runs already read."""
    if len(series) < 2:
        raise InputError("compare needs at least two bags")
    metrics = [series_metrics(run) for run in series]
    written = plot_histories(series, plot_path) if plot_path else None
    return {"bags": metrics, "table": format_metrics_table(metrics), "plot": written}
