"""``bag plot``: time histories of h/b, alpha, beta, beta_c (paper Fig. 15/16 style), PNG."""
import os
from typing import Optional, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (backend first)
import numpy as np  # noqa: E402

from flutter_sim.errors import InputError  # noqa: E402
from flutter_sim.bag.loop import LoopSeries  # noqa: E402
from flutter_sim.metrics import LINEAR_PITCH_LIMIT_DEG, linear_range_end  # noqa: E402

# (label, attribute, scale): h/b as is, angles in degrees, as in the paper's figures.
PANELS = (
    (r"$h/b$", "plunge", 1.0),
    (r"$\alpha$ [deg]", "pitch", np.degrees(1.0)),
    (r"$\beta$ [deg]", "flap", np.degrees(1.0)),
    (r"$\beta_c$ [deg]", "flap_command", np.degrees(1.0)),
)
LINE_STYLES = ("-", "--", "-.", ":")


def check_plot_path(path: str):
    """InputError unless ``path`` names a .png file (not a directory)."""
    if not path.lower().endswith(".png"):
        raise InputError(f"{path}: plot output must be a .png file")
    if os.path.isdir(path):
        raise InputError(f"{path}: is a directory, not a file")


def plotted_samples(run: LoopSeries) -> int:
    """How many samples of a run the history plots draw: up to and including the first one
    outside the linear model's range (`flutter_sim.metrics.linear_range_end`), else all."""
    end = linear_range_end(run.pitch)
    return run.step.size if end is None else end + 1


def plot_histories(series: Sequence[LoopSeries], path: str, labels: Optional[Sequence[str]] = None,
                   title: Optional[str] = None, side_by_side: bool = False) -> str:
    """Write stacked time histories of one or more runs to a PNG.

    A run that leaves the linear model's range (|alpha| > 10 deg) is drawn up to there
    (`plotted_samples`), with a vertical line and a note at that time.

    Parameters
    ----------
    series : sequence of LoopSeries
        Runs to overlay (e.g. open loop and closed loop at the same speed).
    path : str
        Output ``.png`` path; its directory is created.
    labels : sequence of str, optional
        Legend entries, default the bag names.
    title : str, optional
    side_by_side : bool
        One column per run, each with its own vertical scales (open vs closed loop differ by
        orders of magnitude, like the paper's Fig. 15 and 16); default one overlaid column.

    Returns
    -------
    str
        ``path``.
    """
    labels = _prepare(path, series, labels)
    columns = len(series) if side_by_side else 1
    figure, axes = plt.subplots(len(PANELS), columns, sharex=True, squeeze=False,
                                figsize=(7.0 * columns, 8.0))
    for index, (run, label) in enumerate(zip(series, labels)):
        column = axes[:, index if side_by_side else 0]
        style = "-" if side_by_side else LINE_STYLES[index % len(LINE_STYLES)]
        shown = plotted_samples(run)
        for axis, (_, attribute, scale) in zip(column, PANELS):
            line, = axis.plot(run.time_s[:shown], getattr(run, attribute)[:shown] * scale, style, linewidth=1.0,
                              label=label)
            if shown < run.step.size:
                axis.axvline(run.time_s[shown - 1], color=line.get_color(), linewidth=0.8, linestyle=":")
        if shown < run.step.size:
            column[0].set_xlim(run.time_s[0], run.time_s[-1])  # the run's whole time, the note in the rest
            # Top left: a diverging run is still small there.
            column[1].text(0.01, 0.97, f"|alpha| > {LINEAR_PITCH_LIMIT_DEG:g} deg at t = {run.time_s[shown - 1]:.3f} s "
                           "(dotted): outside the linear model, not drawn",
                           transform=column[1].transAxes, fontsize="small", va="top")
        if side_by_side:
            column[0].set_title(label)
    for axis, (ylabel, _, _) in zip(axes[:, 0], PANELS):
        axis.set_ylabel(ylabel)
    for axis in axes.flat:
        axis.grid(True, linewidth=0.3)
    for axis in axes[-1]:
        axis.set_xlabel("t [s]")
    if len(series) > 1 and not side_by_side:
        axes[0, 0].legend(loc="upper right", fontsize="small")
    return _save(figure, path, title)


def plot_psds(series: Sequence[LoopSeries], path: str, labels: Optional[Sequence[str]] = None,
              title: Optional[str] = None) -> str:
    """Write the PSDs (Welch, `flutter_sim.metrics.response_psd`) of h/b, alpha, beta, beta_c
    of one or more runs, overlaid on log-log axes, to a PNG; returns ``path``."""
    from flutter_sim.metrics import response_psd

    labels = _prepare(path, series, labels)
    figure, axes = plt.subplots(len(PANELS), 1, sharex=True, squeeze=False, figsize=(7.0, 8.0))
    for index, (run, label) in enumerate(zip(series, labels)):
        omega, psd = response_psd(run.time_s, {attribute: getattr(run, attribute) * scale
                                               for _, attribute, scale in PANELS})
        for axis, (_, attribute, _) in zip(axes[:, 0], PANELS):
            axis.loglog(omega[1:], psd[attribute][1:], LINE_STYLES[index % len(LINE_STYLES)], linewidth=1.0,
                        label=label)
    for axis, (ylabel, _, _) in zip(axes[:, 0], PANELS):
        axis.set_ylabel(f"PSD {ylabel}" + "$^2$/(rad/s)")
        axis.grid(True, which="both", linewidth=0.3)
    axes[-1, 0].set_xlabel("omega [rad/s]")
    if len(series) > 1:
        axes[0, 0].legend(loc="upper right", fontsize="small")
    return _save(figure, path, title)


def _prepare(path, series, labels):
    """Check the output path, create its directory; the legend labels."""
    check_plot_path(path)
    try:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    except OSError as exc:
        raise InputError(f"{path}: cannot create its directory ({exc.strerror})") from None
    return list(labels) if labels is not None else [s.name for s in series]


def _save(figure, path, title):
    if title:
        figure.suptitle(title)
    figure.tight_layout()
    try:
        figure.savefig(path, dpi=120)
    except OSError as exc:
        raise InputError(f"{path}: cannot write the plot ({exc.strerror})") from None
    finally:
        plt.close(figure)
    return path
