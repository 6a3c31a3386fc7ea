"""``pilefit view``: the interactive viewer (WebGL2) of the eight brushing states on 127.0.0.1.

Shows the fabric on a plane, a sphere, a draped cloth or an OBJ mesh; drag to brush, right-drag
to orbit. RESULTS_DIR is the pipeline's ``results/`` folder (``--dataset`` picks one when it holds
several), a ``results/<dataset>/`` or ``svbrdf/`` folder, or the eight state textures in order.
"""

from __future__ import annotations


def register(sub):
    p = sub.add_parser("view", help="interactive brushing viewer in the web browser (127.0.0.1 only)",
                       description=__doc__)
    p.add_argument("states", nargs="*", metavar="RESULTS_DIR",
                   help="results folder (or <dataset>/, svbrdf/), or the eight state textures")
    p.add_argument("--dataset", help="dataset under a results/ folder that holds several")
    p.add_argument("--mesh", metavar="FILE.obj", help="also show this Wavefront OBJ (needs texture coordinates)")
    p.add_argument("--demo", action="store_true",
                   help="show eight synthetic states (pilefit.brush.demo_states) instead")
    p.add_argument("--demo-size", type=int, default=128, help="texels per side of the demo states")
    p.add_argument("--port", type=int, default=8000, help="TCP port (default 8000; 0 = any free port)")
    p.set_defaults(func=run)


def run(args):
    # deferred: the library loads when the command runs (pilefit --help and the parser stay fast)
    from ..viewer.server import serve

    if args.demo:
        # deferred: the library loads when the command runs (pilefit --help and the parser stay fast)
        from ..brush import demo_states

        if not 1 <= args.demo_size <= 2048:
            raise ValueError(f"--demo-size must be 1-2048, got {args.demo_size}")
        source = demo_states((args.demo_size, args.demo_size))
    elif args.states:
        source = args.states
    else:
        raise ValueError("give a results directory (or the eight state textures), or --demo")
    serve(source, args.port, dataset=args.dataset, mesh=args.mesh)
    return 0
