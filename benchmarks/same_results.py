"""Are the per-tile fits of this checkout the same, bit for bit, as those of another revision?

    python benchmarks/same_results.py --btf FILE.btf [--rev HEAD] [--box X0 Y0 W H]

Checks out ``--rev`` into a temporary git worktree, runs :func:`pilefit.fit.fit_block` on the
same block with the same options in both trees (each in its own process, each with its own
numba cache folder, so no compiled code is shared), for several option sets (balanced, its
luminance mode, the fast preset, model selection, an nlopt solver), and compares every
array the two trees have in common with ``numpy.array_equal``. Channels only one tree has
are listed. Prints one line per option set and exits 1 if anything differs.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

#: name -> (preset, overrides, block shrink): the option sets compared.
CASES = {
    "balanced": ("balanced", {}, 1),
    "luminance": ("balanced", {"mode": "luminance"}, 1),
    "fast": ("fast", {}, 1),
    "model selection": ("balanced", {"model_selection": "bic"}, 1),
    "nlopt LD_LBFGS": ("balanced", {"solver": "nlopt:LD_LBFGS", "max_iterations": 20}, 3),
    "terms": ("balanced", {"terms": "all", "term_scope": "texel"}, 2),
}

_WORKER = r"""
import json, sys
import numpy as np
from pilefit.btf import read_btf
from pilefit.fit import fit_block, resolve_options
btf = read_btf(sys.argv[1]); x0, y0, w, h = json.loads(sys.argv[2]); cases = json.loads(sys.argv[3])
out = {}
for name, (preset, over, shrink) in cases.items():
    r = fit_block(btf, x0, y0, max(1, w // shrink), max(1, h // shrink), resolve_options(preset, dict(over, threads=2)))
    out.update({name + "/" + k: v for k, v in r.items()})
np.savez(sys.argv[4], **out)
"""


def _run(src, btf, box, out, cache):
    env = {**os.environ, "PYTHONPATH": str(src), "NUMBA_CACHE_DIR": str(cache)}
    import json

    subprocess.run([sys.executable, "-c", _WORKER, str(btf), json.dumps(box), json.dumps(CASES), str(out)],
                   check=True, env=env, cwd=tempfile.gettempdir())
    return np.load(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--btf", required=True)
    ap.add_argument("--rev", default="HEAD")
    ap.add_argument("--box", type=int, nargs=4, default=[20, 30, 12, 8], metavar=("X0", "Y0", "W", "H"))
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(tmp / "rev"), a.rev],
                       check=True)
        try:
            old = _run(tmp / "rev" / "src", a.btf, a.box, tmp / "old.npz", tmp / "cache-old")
            new = _run(ROOT / "src", a.btf, a.box, tmp / "new.npz", tmp / "cache-new")
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tmp / "rev")], check=False)
        bad = 0
        for name in CASES:
            ko = {k for k in old.files if k.startswith(name + "/")}
            kn = {k for k in new.files if k.startswith(name + "/")}
            common = sorted(ko & kn)
            diff = [k.split("/", 1)[1] for k in common if not np.array_equal(old[k], new[k], equal_nan=True)]
            only = sorted(k.split("/", 1)[1] for k in ko ^ kn)
            bad += bool(diff)
            print(f"{name}: {len(common)} arrays compared, {'identical' if not diff else 'DIFFER: ' + ', '.join(diff)}"
                  + (f"; only in one tree: {', '.join(only)}" if only else ""))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
