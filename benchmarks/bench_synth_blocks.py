"""CPU and peak memory of synthesising one N x N state, per mode, side by side.

Modes (each in a fresh process, one after the other, ``NUMBA_NUM_THREADS=2``):

* ``dense``: the values rendered in memory (``max_bytes`` unbounded; 12 bytes per texel and pair);
* ``rerender``: block by block, every block rendered on each of the randomised SVD's 4 passes
  (``keep_blocks=False``, the writer before blocks were kept);
* ``keep``: block by block, each block rendered once and kept in a temporary file (the default).

Prints, per mode, wall and CPU seconds (user + system, from ``os.wait4``), peak RSS and the
SHA-256 of the file (``rerender`` and ``keep`` must agree), e.g.
``python benchmarks/bench_synth_blocks.py 150 --modes rerender,keep`` (docs/btf-io.md).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CHILD = r"""
import json, sys
import pilefit.btf.dfmf_write as W
import pilefit.btf.synth as S

out, n, mode = sys.argv[1], int(sys.argv[2]), sys.argv[3]
blocks = {}
write = W.write_btf

def spy(*a, **k):
    r = write(*a, **k)
    blocks.update(r.get("blocks", {}))
    return r

S.write_btf = spy
S.synthesize_dataset(out, width=n, height=n, states=["top_left"], keep_blocks=mode != "rerender",
                     max_bytes=10 ** 13 if mode == "dense" else S.DENSE_VALUES_MAX)
print(json.dumps(blocks))
"""


def run(n, mode, where):
    out = Path(where) / mode
    t0 = time.time()
    p = subprocess.Popen([sys.executable, "-c", CHILD, str(out), str(n), mode], stdout=subprocess.PIPE,
                         text=True, env=dict(os.environ, NUMBA_NUM_THREADS="2"))
    _, status, ru = os.wait4(p.pid, 0)
    text = p.stdout.read()
    if status != 0:
        raise SystemExit(f"{mode}: the synthesis failed (status {status})")
    btf = out / "top_left.btf"
    row = {"mode": mode, "wall_s": round(time.time() - t0, 1), "cpu_s": round(ru.ru_utime + ru.ru_stime, 1),
           "user_s": round(ru.ru_utime, 1), "sys_s": round(ru.ru_stime, 1), "peak_rss_gb": round(ru.ru_maxrss / 1e6, 2),
           "sha256": hashlib.sha256(btf.read_bytes()).hexdigest()[:16],
           "blocks": json.loads(text.strip().splitlines()[-1])}
    btf.unlink()
    return row


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("size", type=int, help="texels per side")
    ap.add_argument("--modes", default="rerender,keep", help="comma-separated: dense, rerender, keep")
    ap.add_argument("--dir", default=None, help="work folder (default: a temporary one)")
    args = ap.parse_args()
    modes = args.modes.split(",")
    bad = set(modes) - {"dense", "rerender", "keep"}
    if bad:
        ap.error(f"unknown modes {sorted(bad)}")
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        rows = [run(args.size, m, tmp) for m in modes]
    for r in rows:
        print(json.dumps(r))
    last = rows[-1]
    for r in rows:
        print(f"{r['mode']}: {r['cpu_s']} s CPU ({r['cpu_s'] / last['cpu_s']:.2f} x {last['mode']}), "
              f"peak RSS {r['peak_rss_gb']} GB, file {r['sha256']}")


if __name__ == "__main__":
    main()
