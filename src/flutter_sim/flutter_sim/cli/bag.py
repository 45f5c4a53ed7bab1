"""``flutter bag``: inspect recorded ROS 2 MCAP bags (info, metrics, plot, export, compare, repair, view).

BAG is a rosbag2 bag directory or an ``.mcap`` file. Messages are decoded with the schemas
stored in the bag. A truncated bag is read up to its last intact record, a chunk damaged in
the middle is skipped, with a warning on stderr (exit 0); ``repair`` writes a finalized copy of
such a bag. A missing path, a non-MCAP file, a bag without the loop's topics or an output
path that cannot be written is a one-line error (exit 2), checked before the bag is read.
"""
import json
import os
import sys

from tqdm import tqdm

from flutter_sim.bag.compare import compare_series
from flutter_sim.bag.export import EXPORT_FORMATS, export_bag
from flutter_sim.bag.info import bag_info, format_info
from flutter_sim.bag.loop import read_loop
from flutter_sim.bag.metrics import format_metrics_table, series_metrics
from flutter_sim.bag.plot import check_plot_path, plot_histories, plot_psds
from flutter_sim.bag.reader import Bag
from flutter_sim.bag.repair import repair_bag
from flutter_sim.errors import InputError


def _bag_arguments(parser):
    parser.add_argument("bags", metavar="BAG", nargs="+",
                        help="bag directory (metadata.yaml + .mcap) or .mcap file")
    parser.add_argument("--decoder", choices=("fast", "mcap_ros2"), default="fast",
                        help="payload decoding: struct fast path from the bag's schema (default) "
                             "or mcap_ros2's generic decoder")


def add_arguments(parser):
    sub = parser.add_subparsers(dest="bag_command", metavar="SUBCOMMAND", parser_class=type(parser))
    sub.required = True
    info = sub.add_parser("info", help="topics, types, counts, rates, duration, step gaps, scenario parameters")
    _bag_arguments(info)
    info.add_argument("--json", action="store_true", help="machine-readable output")
    metrics = sub.add_parser("metrics", help="max |beta|, |beta_c|, settling time or growth rate, peaks, "
                                             "missed steps, command delay p50/p99 (command received "
                                             "by the recorder minus its measurement's publish time)")
    _bag_arguments(metrics)
    metrics.add_argument("--json", action="store_true", help="machine-readable output")
    metrics.add_argument("--psd", metavar="PNG", help="also write the PSDs of h/b, alpha, beta, beta_c to this .png")
    plot = sub.add_parser("plot", help="time histories of h/b, alpha, beta, beta_c to PNG (overlay for several bags)")
    _bag_arguments(plot)
    plot.add_argument("-o", "--output", required=True, help="output .png path")
    plot.add_argument("--label", action="append", help="legend entry per bag (repeat), default the bag names")
    plot.add_argument("--title", help="figure title")
    plot.add_argument("--side-by-side", action="store_true",
                      help="one column per bag with its own scales (default: overlaid)")
    export = sub.add_parser("export", help="CSV or NumPy .npz per topic, one column per field")
    _bag_arguments(export)
    export.add_argument("-o", "--output", required=True,
                        help="output directory (with several bags, one sub-directory per bag)")
    export.add_argument("--format", choices=EXPORT_FORMATS, default="csv", help="file format (default csv)")
    export.add_argument("--topic", action="append", help="topic to export (repeat), default all")
    compare = sub.add_parser("compare", help="two or more bags side by side: metrics table, overlay plot")
    _bag_arguments(compare)
    compare.add_argument("--plot", help="also write the overlay plot to this .png")
    compare.add_argument("--json", action="store_true", help="machine-readable output")
    repair = sub.add_parser("repair", help="finalized copy (summary, index, footer) of a bag cut by a crash "
                                           "or damaged in the middle, with every readable message")
    repair.add_argument("bags", metavar="BAG", nargs=1, help="bag directory or .mcap file")
    repair.add_argument("-o", "--output", help="new bag (default BAG-repaired); must not exist")
    repair.add_argument("--force", action="store_true", help="write the copy even if the bag is intact")
    repair.add_argument("--json", action="store_true", help="machine-readable output")
    view = sub.add_parser("view", help="open the bag in the Rerun viewer (h/b, alpha, beta, beta_c on the step and "
                                       "time axes, events as a text log), or --save it as a .rrd recording")
    view.add_argument("bags", metavar="BAG", nargs=1, help="bag directory or .mcap file")
    view.add_argument("--save", metavar="FILE.rrd", help="write the recording to this file instead of opening a viewer")
    view.add_argument("--decoder", choices=("fast", "mcap_ros2"), default="fast",
                      help="payload decoding (as for the other subcommands)")
    for name, sub_parser in sub.choices.items():
        sub_parser.prog = f"flutter bag {name}"


class _Progress:
    """tqdm byte progress over one bag's files (silent when stderr is not a terminal)."""

    def __init__(self, path):
        total = sum(os.path.getsize(f) for f in Bag(path).files)
        self._bar = tqdm(total=total, unit="B", unit_scale=True, desc=os.path.basename(os.path.normpath(path)),
                         disable=None, leave=False, file=sys.stderr)

    def __call__(self, consumed):
        self._bar.update(consumed)

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self._bar.close()


def _warn(path, warning):
    if warning:
        print(f"flutter bag: warning: {path}: {warning}", file=sys.stderr)


def _print_json(value):
    print(json.dumps(value, indent=2, sort_keys=False, default=str))


def _check_output_file(path):
    """Fail before any reading if a file cannot be created at ``path`` (its directory may be made)."""
    directory = os.path.dirname(os.path.abspath(path))
    while not os.path.exists(directory):  # the nearest existing ancestor must take new entries
        directory = os.path.dirname(directory)
    if not os.path.isdir(directory) or not os.access(directory, os.W_OK | os.X_OK):
        raise InputError(f"{path}: cannot write there ({directory} is not a writable directory)")


def _check_output_directory(path):
    if os.path.exists(path) and not os.path.isdir(path):
        raise InputError(f"{path}: exists and is not a directory (export writes one file per topic into a directory)")
    _check_output_file(os.path.join(path, "probe"))


def run(args) -> int:
    command = args.bag_command
    if command == "repair":
        (path,) = args.bags
        with _Progress(path) as progress:
            result = repair_bag(path, args.output, progress=progress, force=args.force)
        _warn(path, result["warning"])
        if args.json:
            _print_json(result)
        elif result["output"] is None:
            print(f"{path}: intact ({result['messages']} messages), nothing to repair (--force writes a copy)")
        else:
            print(f"{result['output']}: {result['messages']} messages, finalized")
        return 0
    fast = args.decoder == "fast"
    if command == "view":
        (path,) = args.bags
        if args.save:
            _check_output_file(args.save)
        from flutter_sim.bag.view import view_bag  # rerun is imported only for this subcommand
        with _Progress(path) as progress:
            result = view_bag(path, save=args.save, progress=progress, fast=fast)
        _warn(path, result["warning"])
        where = result["output"] or "the Rerun viewer"
        print(f"{where}: {result['samples']} samples, {result['events']} events")
        return 0
    for plot_path in (args.output if command == "plot" else None, getattr(args, "plot", None),
                      getattr(args, "psd", None)):
        if plot_path:  # before the (long) read, not after it
            check_plot_path(plot_path)
            _check_output_file(plot_path)
    if command == "export":
        _check_output_directory(args.output)
        for path in args.bags:
            # Several bags: one sub-directory each, named after the bag.
            output = args.output if len(args.bags) == 1 else os.path.join(args.output, Bag(path).name)
            with _Progress(path) as progress:
                written = export_bag(path, output, args.format, args.topic, progress=progress, fast=fast)
            for topic, file_path in written.items():
                print(f"{topic} -> {file_path}")
        return 0
    if command == "info":
        results = []
        for path in args.bags:
            with _Progress(path) as progress:
                info = bag_info(path, progress=progress, fast=fast)
            _warn(path, info["truncation"] and info["truncation"]["warning"])
            results.append(info)
        if args.json:
            _print_json(results if len(results) > 1 else results[0])
        else:
            print("\n\n".join(format_info(info) for info in results))
        return 0
    series = []
    for path in args.bags:
        with _Progress(path) as progress:
            run_series = read_loop(path, progress=progress, fast=fast)
        _warn(path, run_series.warning)
        series.append(run_series)
    if command == "plot":
        if args.label and len(args.label) != len(series):
            raise InputError(f"{len(args.label)} --label given for {len(series)} bags")
        print(plot_histories(series, args.output, labels=args.label, title=args.title,
                             side_by_side=args.side_by_side))
        return 0
    if command == "metrics":
        metrics = [series_metrics(run_series) for run_series in series]
        if args.json:
            _print_json(metrics if len(metrics) > 1 else metrics[0])
        else:
            print(format_metrics_table(metrics))
        if args.psd:
            written = plot_psds(series, args.psd, title="PSD of the response")
            print(f"psd: {written}", file=sys.stderr if args.json else sys.stdout)
        return 0
    result = compare_series(series, args.plot)
    if args.json:
        _print_json({"bags": result["bags"], "plot": result["plot"]})
    else:
        print(result["table"])
        if result["plot"]:
            print(f"plot: {result['plot']}")
    return 0
