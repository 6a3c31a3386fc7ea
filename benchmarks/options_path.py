"""How straight is the per-tile stage? Follow ``options`` from :func:`pilefit.fit.fit_block`.

    python benchmarks/options_path.py [--btf FILE.btf] [--preset balanced] [--set key=value ...]

Fits one 4 x 4 block with a profiler hook that records every Python call (in ``pilefit``)
that receives the options dict itself as an argument, in call order: the stops. Prints the
stops, the modules they are in, and the returns: the times the path comes back to a module it
had already left (consecutive stops in one module count once). A straight line
(pairs -> NDF -> initial axes -> fit -> model selection -> outputs) returns rarely.
"""

from __future__ import annotations

import argparse
import sys
import tempfile


def options_path(btf, options, box=(0, 0, 4, 4), pooled=None):
    """``[(module, function), ...]``: the calls of ``fit_block`` that are passed ``options``."""
    from pilefit.fit import fit_block

    stops = []

    def hook(frame, event, arg):
        if event != "call":
            return
        mod = frame.f_globals.get("__name__", "")
        if not mod.startswith("pilefit"):
            return
        code = frame.f_code
        args = [frame.f_locals.get(n) for n in code.co_varnames[:code.co_argcount + code.co_kwonlyargcount]]
        if any(a is options for a in args):
            stops.append((mod, code.co_name))

    sys.setprofile(hook)
    try:
        fit_block(btf, *box, options, pooled=pooled)
    finally:
        sys.setprofile(None)
    return stops


def returns(stops):
    """Times the path comes back to a module it had left (runs of one module count once)."""
    seen, last, n = set(), None, 0
    for mod, _ in stops:
        if mod == last:
            continue
        if mod in seen:
            n += 1
        seen.add(mod)
        last = mod
    return n


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--btf")
    ap.add_argument("--preset", default="balanced")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    ap.add_argument("--pool-inside", action="store_true",
                    help="let fit_block compute the state's pooled estimates itself (if it still can)")
    args = ap.parse_args(argv)
    from pilefit.btf import read_btf, synthesize_dataset
    from pilefit.fit import pool_state, resolve_options

    with tempfile.TemporaryDirectory() as d:
        path = args.btf
        if path is None:
            path = synthesize_dataset(d, width=8, height=8, states=["center_right"])["states"]["center_right"]["btf"]
        btf = read_btf(path)
        options = resolve_options(args.preset, args.set)
        from pilefit.fit.pool import needs_pool
        pooled = pool_state(btf, options) if needs_pool(options) and not args.pool_inside else None
        stops = options_path(btf, options, pooled=pooled)
    for mod, fn in stops:
        print(f"  {mod}.{fn}")
    print(f"{len(stops)} stops in {len({m for m, _ in stops})} modules, {returns(stops)} returns to a module "
          f"already left")
    return 0


if __name__ == "__main__":
    sys.exit(main())
