"""``flutter cfd``: the Euler solver's entry points (steady NACA 0012, forced harmonic motion, ROM sweep)."""
import json
import os

from ..errors import InputError, parse_number_option


def add_arguments(parser):
    sub = parser.add_subparsers(dest="cfd_command", metavar="steady|harmonic|roms", parser_class=type(parser))
    sub.required = True
    steady = sub.add_parser("steady", help="steady NACA 0012: C_l, C_d, C_m (quarter chord)")
    steady.add_argument("--mach", required=True, metavar="M")
    steady.add_argument("--alpha", default="0", metavar="DEG", help="angle of attack [deg] (default 0)")
    _common(steady)
    steady.add_argument("--max-iterations", default="30000", metavar="N")
    steady.add_argument("--residual-drop", default="1e-10", metavar="R",
                        help="stop when the RMS density residual has dropped by this factor (default 1e-10)")
    steady.add_argument("--coefficient-tolerance", nargs=3, default=["2e-5", "2e-6", "2e-6"],
                        metavar=("CL", "CD", "CM"),
                        help="or when C_l, C_d, C_m change by less than these over 500 iterations "
                             "(default 2e-5 2e-6 2e-6; 0 0 0 disables)")
    harmonic = sub.add_parser("harmonic", help="forced harmonic motion: first harmonic of C_l, C_m, C_beta")
    harmonic.add_argument("--mach", required=True, metavar="M")
    harmonic.add_argument("--k", required=True, metavar="K", help="reduced frequency omega b / U")
    harmonic.add_argument("--dof", required=True, choices=("pitch", "plunge", "flap"))
    harmonic.add_argument("--flap", default="plain", metavar="KIND", help="plain, morph2, morph3, morph4")
    harmonic.add_argument("--amplitude", default="0.001", metavar="A",
                          help="amplitude of h/b or of the angle [rad] (default 0.001)")
    harmonic.add_argument("--a", default="-0.4", metavar="A", help="elastic axis [semichords from mid-chord]")
    harmonic.add_argument("--c", default="0.6", metavar="C", help="flap hinge [semichords from mid-chord]")
    harmonic.add_argument("--motion", default="transpiration", choices=("transpiration", "ale"))
    harmonic.add_argument("--periods", default="3", metavar="N", help="periods after the one-period ramp")
    harmonic.add_argument("--ds", default="0.2", metavar="DS", help="time step in s = U t / b")
    _common(harmonic)
    roms = sub.add_parser("roms", help="train the Euler ROMs of flaps x Mach numbers in parallel (cached ones skipped)")
    roms.add_argument("--grid", default="G1", metavar="G0|G1|G2|G3")
    roms.add_argument("--flaps", nargs="+", default=["plain"], metavar="KIND",
                      help="plain, morph2, morph3, morph4 or all (default plain)")
    roms.add_argument("--machs", nargs="+", required=True, metavar="M")
    roms.add_argument("--workers", default="1", metavar="N", help="parallel worker processes (default 1)")
    roms.add_argument("--preset", metavar="NAME", help="structural preset (default karpel1981)")
    roms.add_argument("--json", action="store_true", help="print one JSON object per case on stdout")


def _common(parser):
    parser.add_argument("--grid", default="G1", metavar="G0|G1|G2|G3")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.add_argument("--plot", metavar="DIR", help="write PNG figures into DIR")


def _plot_dir(path):
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--plot {path}: cannot create directory ({exc.strerror})") from None
    return path


def run(args):
    return {"steady": _steady, "harmonic": _harmonic, "roms": _roms}[args.cfd_command](args)


def _roms(args):
    from dataclasses import asdict

    from tqdm import tqdm

    from ..aero.euler.sweep import sweep_roms
    from ..errors import RunFailed
    from ..flaps import resolve_flap_kinds
    from ..structure import resolve_parameters

    flaps = [kind for selection in args.flaps for kind in resolve_flap_kinds(selection)]
    machs = [parse_number_option(value, "machs") for value in args.machs]
    workers = parse_number_option(args.workers, "workers", 1, 1024)
    if workers != int(workers):
        raise InputError(f"--workers must be a whole number, got {args.workers}")

    def report(outcome):
        if args.json:
            tqdm.write(json.dumps(dict(asdict(outcome), grid=args.grid)))
        elif outcome.status == "failed":
            tqdm.write(f"{args.grid} {outcome.flap} M{outcome.mach:g}: FAILED: {outcome.error}")
        else:
            tqdm.write(f"{args.grid} {outcome.flap} M{outcome.mach:g}: {outcome.status}, ARMA({outcome.na}, "
                       f"{outcome.nb}), held-out NRMSE {', '.join(f'{e:.4f}' for e in outcome.heldout_nrmse)}; "
                       f"CPU {outcome.cpu_s:.0f} s")

    outcomes = sweep_roms(resolve_parameters(preset=args.preset), flaps, machs, "euler", {"grid": args.grid, "progress": False},
                          workers=int(workers), report=report)
    failed = [o for o in outcomes if o.status == "failed"]
    if failed:
        raise RunFailed(f"{len(failed)} of {len(outcomes)} cases failed: "
                        + "; ".join(f"{o.flap} M{o.mach:g}" for o in failed))
    return 0


def _steady(args):
    from tqdm import tqdm

    from ..aero.euler.source import EulerSource, check_grid_and_mach, steady_flow

    mach = parse_number_option(args.mach, "mach")
    alpha = parse_number_option(args.alpha, "alpha", -20.0, 20.0)
    check_grid_and_mach(args.grid, mach, EulerSource.MACH_RANGE)
    max_iterations = int(parse_number_option(args.max_iterations, "max-iterations", 1, 1e7))
    drop = parse_number_option(args.residual_drop, "residual-drop", 1e-16, 1.0)
    tolerance = [parse_number_option(value, "coefficient-tolerance", 0.0, 1.0) for value in args.coefficient_tolerance]
    bar = tqdm(total=max_iterations, desc=f"steady {args.grid} M{mach:g} a{alpha:g}", unit="it", leave=False)

    def progress(iteration, relative):
        bar.n = iteration
        bar.set_postfix_str(f"residual {relative:.1e}", refresh=True)

    flow, history = steady_flow(args.grid, mach, alpha, residual_drop=drop, max_iterations=max_iterations,
                                progress=progress, coefficient_tolerance=tuple(tolerance) if any(tolerance) else None)
    bar.close()
    result = dict(flow.steady_coefficients(), cells=flow.grid.cells, residual_drop=float(history[-1] / history[0]),
                  iterations=len(history), grid=args.grid, mach=mach, alpha_deg=alpha)
    result = {key: (float(value) if not isinstance(value, str) else value) for key, value in result.items()}
    result["cells"], result["iterations"] = int(result["cells"]), int(result["iterations"])
    if args.plot:
        from ..aero.euler import plots
        out = _plot_dir(args.plot)
        tag = f"{args.grid}_M{mach:g}_a{alpha:g}"
        plots.plot_residual(history, os.path.join(out, f"residual_{tag}.png"), f"{args.grid}, M {mach:g}, alpha {alpha:g} deg")
        plots.plot_pressure(flow, os.path.join(out, f"cp_{tag}.png"), f"C_p, {args.grid}, M {mach:g}, alpha {alpha:g} deg")
        plots.plot_mach_field(flow, os.path.join(out, f"mach_{tag}.png"), f"Mach, {args.grid}, M {mach:g}, alpha {alpha:g} deg")
    if args.json:
        print(json.dumps(result))
    else:
        print(f"{args.grid} ({result['cells']} cells), Mach {mach:g}, alpha {alpha:g} deg: C_l {result['cl']:.6f}, "
              f"C_d {result['cd']:.6f}, C_m(c/4) {result['cm']:.6f}, residual drop {result['residual_drop']:.1e} "
              f"in {result['iterations']} iterations")
    return 0


def _harmonic(args):
    import numpy as np

    from ..aero.euler.harmonic import harmonic_response
    from ..aero.euler.source import EulerSource
    from ..flaps import flap_order

    source = EulerSource(parse_number_option(args.a, "a", -1, 1), parse_number_option(args.c, "c", -1, 1), flap_order(args.flap),
                         parse_number_option(args.mach, "mach"), grid=args.grid, motion=args.motion,
                         ds=parse_number_option(args.ds, "ds", 1e-4, 10.0), progress=True)
    k = parse_number_option(args.k, "k", 1e-4, 100.0)
    response, motion, loads = harmonic_response(source, k, args.dof, parse_number_option(args.amplitude, "amplitude"),
                                                periods=parse_number_option(args.periods, "periods", 1, 1000))
    names = ("C_l", "C_m", "C_beta")
    result = {"grid": args.grid, "mach": source.mach, "k": k, "dof": args.dof, "flap": args.flap,
              "motion": args.motion, "amplitude": float(args.amplitude),
              "mean_inner_iterations": float(np.mean(source.last_run.inner_counts))}
    for name, value in zip(names, response):
        result[name] = {"magnitude": float(abs(value)), "phase_deg": float(np.degrees(np.angle(value))),
                        "real": float(value.real), "imag": float(value.imag)}
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        out = _plot_dir(args.plot)
        fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
        for ax, name, column in zip(axes, names, loads.T):
            ax.plot(motion.s, column)
            ax.set_ylabel(name)
            ax.grid(True, alpha=0.3)
        axes[-1].set_xlabel("s = U t / b")
        fig.suptitle(f"{args.dof} k={k:g}, M {source.mach:g}, {args.grid}, {args.motion}")
        fig.tight_layout()
        fig.savefig(os.path.join(out, f"harmonic_{args.dof}_k{k:g}_M{source.mach:g}_{args.grid}.png"), dpi=120)
        plt.close(fig)
    if args.json:
        print(json.dumps(result))
    else:
        for name in names:
            print(f"{name}: |H| {result[name]['magnitude']:.5f}, phase {result[name]['phase_deg']:.2f} deg")
    return 0
