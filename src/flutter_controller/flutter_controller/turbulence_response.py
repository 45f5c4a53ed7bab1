"""Response to turbulence below the open-loop flutter speed: RMS and PSDs, open against closed loop.

What flutter-suppression tests report under turbulence: the RMS of plunge, pitch, flap and
command and their power spectral densities, the same gust record and sensor noise (one seed)
open and closed loop, at a speed below the open-loop flutter speed (where the open loop is
stable and the comparison means something).
"""
import numpy as np
from tqdm import tqdm

from flutter_sim.metrics import response_psd, rms

from .builtin import make_controller
from .simulation import simulate

DEFAULT_SPEED_RATIO = 0.95
DEFAULT_DURATION_S = 20.0
# (label, controller spec): open loop and the controller's LQG in two state-weight conventions
# (rate-aware on a scenario whose actuator has a rate limit, as by default: `builtin`).
DEFAULT_LOOPS = (("open", "none"), ("lqg", "lqg"), ("lqg structural", {"name": "lqg", "state_weight": "structural"}))
SIGNALS = ("plunge", "pitch", "flap", "flap_command")


def turbulence_response(scenarios, speed_ratio=DEFAULT_SPEED_RATIO, duration_s=DEFAULT_DURATION_S,
                        loops=DEFAULT_LOOPS, progress=True):
    """RMS and PSDs per flap and loop.

    Parameters
    ----------
    scenarios : dict
        flap kind -> `flutter_sim.scenario.Scenario` (its sensors and turbulence are used;
        speed and duration replaced, no pitch-rate kick).
    speed_ratio : float
        v* / v*_f(open loop), below 1.
    duration_s : float
    loops : sequence of (label, controller spec)

    Returns
    -------
    dict
        kind -> label -> {"rms": {signal: value (h/b; angles in deg)}, "omega": (m,) rad/s,
        "psd": {signal: (m,)} (h/b^2 or deg^2 per rad/s)}; plus per kind "pitch_rms_change"
        {label: closed / open - 1} for every closed loop.
    """
    out = {}
    total = len(scenarios) * len(loops)
    with tqdm(total=total, desc="turbulence", unit="run", disable=not progress, leave=False) as bar:
        for kind, base in scenarios.items():
            scenario = base.with_changes(speed_ratio=speed_ratio, duration_s=duration_s, pitch_rate_deg_s=0.0)
            runs = {}
            for label, spec in loops:
                result = simulate(scenario, make_controller(spec, scenario))
                signals = {name: getattr(result, name) * (1.0 if name == "plunge" else np.degrees(1.0))
                           for name in SIGNALS}
                omega, psd = response_psd(result.time_s, signals)
                runs[label] = {"rms": {name: rms(value) for name, value in signals.items()},
                               "omega": omega, "psd": psd}
                bar.update()
            open_label = loops[0][0]
            runs["pitch_rms_change"] = {label: runs[label]["rms"]["pitch"] / runs[open_label]["rms"]["pitch"] - 1
                                        for label, _ in loops[1:]}
            out[kind] = runs
    return out


def rms_table(results, loops=DEFAULT_LOOPS):
    """Markdown table rows: flap, loop, RMS h/b, alpha, beta, beta_c [deg], change of RMS alpha."""
    lines = ["| flap | loop | RMS h/b | RMS alpha [deg] | RMS beta [deg] | RMS beta_c [deg] | RMS alpha vs open |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for kind, runs in results.items():
        for label, _ in loops:
            values = runs[label]["rms"]
            change = runs["pitch_rms_change"].get(label)
            lines.append(f"| {kind} | {label} | {values['plunge']:.3e} | {values['pitch']:.4f} | "
                         f"{values['flap']:.4f} | {values['flap_command']:.4f} | "
                         + ("-" if change is None else f"{100 * change:+.1f} %") + " |")
    return lines


def plot_psds(results, path, loops=DEFAULT_LOOPS):
    """PNG: PSD of h/b, alpha, beta, beta_c (rows) per flap (columns), the loops overlaid."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kinds = list(results)
    figure, axes = plt.subplots(len(SIGNALS), len(kinds), sharex=True, squeeze=False,
                                figsize=(3.6 * len(kinds), 8.0))
    units = {"plunge": "(h/b)$^2$", "pitch": "deg$^2$", "flap": "deg$^2$", "flap_command": "deg$^2$"}
    for column, kind in enumerate(kinds):
        for row, name in enumerate(SIGNALS):
            axis = axes[row, column]
            for label, _ in loops:
                run = results[kind][label]
                axis.loglog(run["omega"][1:], run["psd"][name][1:], linewidth=0.9, label=label)
            axis.grid(True, which="both", linewidth=0.3)
            if column == 0:
                axis.set_ylabel(f"{name}\n{units[name]}/(rad/s)")
        axes[0, column].set_title(kind)
        axes[-1, column].set_xlabel("omega [rad/s]")
    axes[0, 0].legend(fontsize="small")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path
