"""``bag metrics``: response metrics of a recorded run, missed steps, command delay.

The command delay is the bag's own: a command's log time (its receive time at the recorder)
minus the publish time of the measurement it answers. It is not ``flutter launch``'s
``latency_us``, which the plant measures itself (measurement sent -> the answering command
received by the plant, on its monotonic clock); the two differ by where the command is received.
"""
from typing import Callable, Optional

import numpy as np

from flutter_sim.metrics import linear_response_metrics
from flutter_sim.bag.loop import LoopSeries, missed_steps, read_loop

LATENCY_PERCENTILES = (50, 99)


def series_metrics(series: LoopSeries) -> dict:
    """Metrics of one run's time histories.

    The response numbers are those of the part inside the linear model's range
    (|alpha| <= 10 deg, `flutter_sim.metrics.linear_response_metrics`); ``linear_range_end_s`` says
    where a run left it (None: never).

    Returns
    -------
    dict
        JSON-ready: ``bag``, ``source`` (topic of the response), ``samples``, ``duration_s``,
        the fields of :class:`flutter_sim.metrics.ResponseMetrics` (max |beta|, |beta_c| and
        peak |alpha| in deg, peak |h/b|, 5 % settling time in s or None, growth rate of the
        pitch peaks in 1/s, diverging, RMS of h/b, alpha, beta, beta_c), ``missed_steps`` (see
        :func:`flutter_sim.bag.loop.missed_steps`), ``commands``, ``command_delay_p50_us``,
        ``command_delay_p99_us`` (module docstring; None without matched command/measurement pairs), ``scenario``,
        ``warning``.
    """
    response, end_s = linear_response_metrics(series.time_s, series.plunge, series.pitch, series.flap,
                                              series.flap_command)
    out = {"bag": series.name, "source": series.source, "samples": int(series.step.size),
           "duration_s": float(series.time_s[-1] - series.time_s[0])}
    out.update(response.as_dict())
    out["linear_range_end_s"] = end_s
    out["missed_steps"] = missed_steps(series)
    out["commands"] = int(series.command_steps.size)
    for percentile in LATENCY_PERCENTILES:
        out[f"command_delay_p{percentile}_us"] = (float(np.percentile(series.latency_ns, percentile)) * 1e-3
                                                  if series.latency_ns.size else None)
    out["scenario"] = series.scenario
    out["warning"] = series.warning
    return out


def bag_metrics(path: str, progress: Optional[Callable[[int], None]] = None, fast: bool = True) -> dict:
    """Read a bag's loop topics in one streaming pass and compute :func:`series_metrics`."""
    return series_metrics(read_loop(path, progress=progress, fast=fast))


def _number(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


METRIC_ROWS = (
    ("max |beta| [deg]", "max_flap_deg", ".4f"),
    ("max |beta_c| [deg]", "max_flap_command_deg", ".4f"),
    ("peak |alpha| [deg]", "peak_pitch_deg", ".4f"),
    ("peak |h/b|", "peak_plunge", ".5f"),
    ("settling time 5 % [s]", "settling_time_s", ".4f"),
    ("growth rate [1/s]", "growth_rate_per_s", ".4f"),
    ("diverging", "diverging", ""),
    ("left |alpha| <= 10 deg at [s]", "linear_range_end_s", ".4f"),
    ("rms h/b", "rms_plunge", ".3e"),
    ("rms alpha [deg]", "rms_pitch_deg", ".4f"),
    ("rms beta [deg]", "rms_flap_deg", ".4f"),
    ("rms beta_c [deg]", "rms_flap_command_deg", ".4f"),
    ("missed steps", ("missed_steps", "total"), "d"),
    ("  measurement gaps", ("missed_steps", "measurement_gaps"), "d"),
    ("  unanswered", ("missed_steps", "unanswered"), "d"),
    ("  missed_step events", ("missed_steps", "events"), "d"),
    ("command delay p50 [us]", "command_delay_p50_us", ".1f"),
    ("command delay p99 [us]", "command_delay_p99_us", ".1f"),
    ("samples", "samples", "d"),
    ("duration [s]", "duration_s", ".4f"),
    ("source", "source", ""),
)


def _cell(metrics: dict, key, spec: str) -> str:
    value = metrics[key[0]][key[1]] if isinstance(key, tuple) else metrics[key]
    if isinstance(value, (bool, str)):
        return str(value)
    return _number(value, spec)


def format_metrics_table(all_metrics) -> str:
    """Side-by-side text table of several :func:`series_metrics` results (one column each)."""
    names = [m["bag"] for m in all_metrics]
    label_width = max(len(label) for label, _, _ in METRIC_ROWS)
    cells = [[_cell(m, key, spec) for m in all_metrics] for _, key, spec in METRIC_ROWS]
    widths = [max(len(names[j]), *(len(row[j]) for row in cells)) for j in range(len(names))]
    lines = [" " * label_width + "  " + "  ".join(f"{n:>{w}}" for n, w in zip(names, widths))]
    for (label, _, _), row in zip(METRIC_ROWS, cells):
        lines.append(f"{label:<{label_width}}  " + "  ".join(f"{c:>{w}}" for c, w in zip(row, widths)))
    return "\n".join(lines)
