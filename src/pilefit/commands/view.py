"""``pilefit view``: the interactive viewer (WebGL2) of the eight brushing states on 127.0.0.1."""

from __future__ import annotations


def register(sub):
    p = sub.add_parser("view", help="interactive brushing viewer in the web browser (127.0.0.1 only)",
                       description=__doc__)
    p.add_argument("states", nargs="*", metavar="RESULTS_DIR",
                   help="results directory with <state>.exr (or svbrdf/<state>.exr), or the eight textures")
    p.add_argument("--demo", action="store_true",
                   help="show eight synthetic states (pilefit.brush.demo_states) instead")
    p.add_argument("--demo-size", type=int, default=128, help="texels per side of the demo states")
    p.add_argument("--port", type=int, default=8000, help="TCP port (default 8000; 0 = any free port)")
    p.set_defaults(func=run)


def run(args):
    from ..viewer.server import serve

    if args.demo:
        from ..brush import demo_states

        source = demo_states((args.demo_size, args.demo_size))
    elif args.states:
        source = args.states
    else:
        raise ValueError("give a results directory (or the eight state textures), or --demo")
    serve(source, args.port)
    return 0
