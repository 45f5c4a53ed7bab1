"""``flutter analyze``: open-loop flutter speed, frequency and mode (root locus or p-k)."""
import json
import os

from ..aero.registry import DEFAULT_SOURCE, check_mach, source_names
from ..analysis import V_MIN, analyze, format_table
from ..errors import InputError, parse_number_option


def add_aero_argument(parser, default=DEFAULT_SOURCE):
    """``--aero NAME``: the ROM's training source (every command that builds a ROM takes it)."""
    parser.add_argument("--aero", default=default, metavar="|".join(source_names()),
                        help="aerodynamic training source of the ROM (a Mach number outside its range "
                             f"is an error; README: which to use when; default {DEFAULT_SOURCE})")


def add_plant_argument(parser):
    """``--plant rom|full``, ``--aero-grid`` and ``--aero-motion``: the plant of a time simulation
    (scenario keys ``plant``, ``aero_grid``, ``aero_motion``)."""
    parser.add_argument("--plant", choices=("rom", "full"),
                        help="rom: the structure with the source's ROM (default); full: the structure "
                             "coupled step by step to the source itself (vortex, euler)")
    parser.add_argument("--aero-grid", metavar="G0|G1|G2|G3",
                        help="CFD grid of the euler source, for its ROM and its full-order plant "
                             "(default G1; G0: the 2,560-cell test grid)")
    parser.add_argument("--aero-motion", choices=("transpiration", "ale"),
                        help="motion of the euler source, for its ROM and its full-order plant: transpiration "
                             "(default: the motion as wall velocity on the fixed grid) or ale (the grid moves "
                             "with the motion, as the paper's CFD; about the same cost)")


def add_arguments(parser):
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--preset", metavar="NAME", help="structural preset (default karpel1981)")
    source.add_argument("--params", metavar="FILE", help="YAML parameter file with a 'structure:' mapping")
    parser.add_argument("--flap", default="plain", metavar="KIND|all",
                        help="plain, morph2, morph3, morph4 or all (default plain)")
    parser.add_argument("--mach", default="0", metavar="M", help="Mach number (default 0)")
    add_aero_argument(parser)
    parser.add_argument("--method", default="rom", choices=("rom", "pk"),
                        help="rom: root locus of the ROM-based model (Eq. 13); pk: p-k with exact "
                             "Theodorsen loads (plain flap, Mach 0)")
    parser.add_argument("--v-max", default="2.0", metavar="V", help="largest v* scanned (default 2)")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.add_argument("--plot", metavar="DIR", help="write the root-locus figure (PNG) into DIR, named by "
                        "method, flap(s), Mach and source: root_locus_rom_plain_mach0_vortex.png")


def run(args):
    from ..flaps import resolve_flap_kinds
    from ..flutter import plot_root_locus
    from ..structure import resolve_parameters

    params = resolve_parameters(preset=args.preset, params_file=args.params)
    flap_kinds = resolve_flap_kinds(args.flap)
    mach = check_mach(args.aero, parse_number_option(args.mach, "mach", 0.0, 1.0))
    v_max = parse_number_option(args.v_max, "v-max", 2 * V_MIN, 100.0)
    if args.method == "pk":
        if flap_kinds != ["plain"]:
            raise InputError("--method pk supports the plain flap only (exact Theodorsen / NACA 496 loads)")
        if mach != 0.0:
            raise InputError("--method pk is incompressible: use --mach 0")
    rows, loci, results = analyze(params, flap_kinds, mach, args.method, v_max, progress=True, aero=args.aero)
    figure = None
    if args.plot:
        try:
            os.makedirs(args.plot, exist_ok=True)
        except OSError as exc:
            raise InputError(f"--plot {args.plot}: cannot create directory ({exc.strerror})") from None
        # Every input that changes the figure is in its name: runs into one DIR do not overwrite each other.
        figure = os.path.join(args.plot, f"root_locus_{args.method}_{args.flap}_mach{mach:g}_{args.aero}.png")
        plot_root_locus(loci, figure, titles=[f"{k}, Mach {mach:g} ({args.method}, {args.aero})" for k in flap_kinds],
                        flutter_results=results)
    if args.json:
        print(json.dumps({"results": rows}))
    else:
        print(format_table(rows))
        if figure:
            print(f"root-locus figure: {figure}")
    return 0
