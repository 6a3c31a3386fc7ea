"""Scaling of the fit (issue 8): time and memory against tile size and texel count, and the
speed-up from 1 to 2 parallel jobs.

Every measurement is a fresh subprocess (``scaling_worker.py``) so its peak resident memory
(``VmHWM``) belongs to that fit alone; each worker first loads the compiled kernels on one
texel (not timed) and records its resident memory then (``base MiB``), so ``peak - base`` is the
memory the fit itself added. Workers fit with ``scaling.preset`` and one numba thread unless
stated. Data: the realistic synthetic dataset of ``scaling.data_size`` texels per side.

* tile sizes: one ``t x t`` tile, ``pilefit.fit.fit_btf(region=..., tile=t)``;
* texel counts: ``n`` texels as rows of a 16-texel-wide region, fitted in 16 x 16 tiles;
* parallel jobs: the same texels fitted by 1 job, by 2 concurrent jobs (half the rows each; wall
  time of both), and by 1 job with 2 numba threads.

Each worker also fits its block a second time under ``tracemalloc`` (the NumPy peak; the
1-job row reports how much slower the traced run was, which is why timed runs are untraced).

Run alone: ``.venv/bin/python benchmarks/scaling.py --config benchmarks/sweep.yaml --out benchmarks/out/``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path[:0] = [str(Path(__file__).resolve().parents[1])]  # run as `python benchmarks/scaling.py`: `benchmarks` importable

# benchmarks.common first: it pins numba / BLAS to one core before they load (workers: spawn's env)
from benchmarks.common import load_config, make_synthetic  # noqa: E402
from pilefit import bench  # noqa: E402

HERE = Path(__file__).resolve().parent


def spawn(job, threads=1):
    env = dict(os.environ, NUMBA_NUM_THREADS=str(threads), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
               MKL_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, str(HERE / "scaling_worker.py"), json.dumps(job)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def collect(proc):
    out, err = proc.communicate()
    if proc.returncode != 0:
        raise RuntimeError(f"scaling worker failed (rc {proc.returncode}): {err[-2000:]}")
    return json.loads(out.strip().splitlines()[-1])


def run(cfg, out):
    """All scaling measurements; returns rows (``kind``, ``texels``, ``tile``, seconds, memory)."""
    sc = cfg.get("scaling", {})
    size = int(sc.get("data_size", 32))
    seed = int(cfg["seed"])
    path, _ = make_synthetic(out / "data" / f"realistic-{size}-seed{seed}", size, seed, cfg["state"], None)
    base = {"btf": str(path), "preset": sc.get("preset", "fast"), "seed": seed, "threads": 1}
    rows = []

    def record(kind, texels, tile, res, jobs=1, threads=1, **extra):
        r = {"kind": kind, "texels": texels, "tile": tile, "jobs": jobs, "threads": threads,
             "seconds": res["seconds"], "ms_per_texel": 1e3 * res["seconds"] / texels,
             "cpu_ms_per_texel": 1e3 * res["cpu_s"] / texels if "cpu_s" in res else float("nan"),
             "base_mib": res["base_mib"], "peak_mib": res["peak_mib"],
             "fit_mib": res["peak_mib"] - res["base_mib"], "traced_mib": res.get("traced_mib", float("nan")),
             "preset": base["preset"], "load": os.getloadavg()[0], **extra}
        rows.append(r)
        print(f"[scaling] {kind:<10} texels {texels:5d} tile {tile:3d} jobs {jobs} threads {threads}: "
              f"{r['seconds']:.2f} s, {r['ms_per_texel']:.2f} ms/texel, peak {r['peak_mib']:.0f} MiB "
              f"(+{r['fit_mib']:.0f})", flush=True)
        return r

    for t in sc.get("tiles", [4, 8, 16]):
        t = min(int(t), size)
        res = collect(spawn(dict(base, tile=t, region=[0, 0, t, t])))
        record("tile", t * t, t, res)
    for n in sc.get("texels", [64, 256]):
        w = min(16, size)
        h = max(1, min(size, int(n) // w))
        res = collect(spawn(dict(base, tile=16, region=[0, 0, w, h])))
        record("texels", w * h, 16, res)
    # 1 -> 2 parallel jobs on the same texels
    w = min(16, size)
    h = max(2, min(size, int(max(sc.get("texels", [256]))) // w))
    h -= h % 2
    one = collect(spawn(dict(base, tile=16, region=[0, 0, w, h])))
    r1 = record("parallel", w * h, 16, one, jobs=1)
    start = time.time() + 15.0  # both workers have loaded their kernels by then (else: wall from the first start)
    procs = [spawn(dict(base, tile=16, region=[0, k * h // 2, w, h // 2], start_at=start, trace=False))
             for k in range(2)]
    res2 = [collect(p) for p in procs]
    wall = max(r["t_end"] for r in res2) - min(r["t_start"] for r in res2)
    two = {"seconds": wall, "base_mib": max(r["base_mib"] for r in res2), "peak_mib": max(r["peak_mib"] for r in res2)}
    r2 = record("parallel", w * h, 16, two, jobs=2, speedup=r1["seconds"] / wall)
    thr = collect(spawn(dict(base, tile=16, region=[0, 0, w, h], threads=2), threads=2))
    record("parallel", w * h, 16, thr, jobs=1, threads=2, speedup=r1["seconds"] / thr["seconds"])
    r1["overhead"] = one["traced_s"] / one["seconds"] - 1
    assert r2["jobs"] == 2
    return rows


COLUMNS = ["kind", "texels", "tile", "jobs", "threads", "seconds", "ms_per_texel", "cpu_ms_per_texel", "peak_mib", "fit_mib",
           "traced_mib", "speedup", "overhead"]
HEADERS = ["measurement", "texels", "tile", "jobs", "numba threads", "wall s", "wall ms/texel", "CPU ms/texel",
           "peak RSS MiB",
           "RSS above base MiB", "traced NumPy peak MiB", "speed-up vs 1 job", "tracemalloc time overhead"]


def doc_section(rows):
    return ["## Scaling", "",
            "Fresh subprocess per measurement (`benchmarks/scaling.py`), realistic synthetic data; *peak RSS* is "
            "the process's peak resident memory `VmHWM` (includes Python, NumPy, numba and the compiled kernels, *base*), "
            "*RSS above base* what the fit added to it (0 where the fit stayed below the peak of loading the kernels), *traced NumPy peak* the tracemalloc peak of the same fit run again. The 2-job row runs two processes at once on half the rows each "
            "(wall time until both finish). Wall times depend on the other jobs sharing the machine's 2 cores (the "
            f"1-minute load average was {min(r['load'] for r in rows):.1f}-{max(r['load'] for r in rows):.1f} "
            "during these runs); the CPU time per texel does not.", "",
            bench.markdown_table(rows, COLUMNS, HEADERS)]


def main(argv=None):
    ap = argparse.ArgumentParser(description="scaling runs (issue 8)")
    ap.add_argument("--config", default=str(HERE / "sweep.yaml"))
    ap.add_argument("--out", default=str(HERE / "out"))
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args(argv)
    cfg = load_config(a.config, a.quick)
    rows = run(cfg, Path(a.out))
    bench.write_csv(rows, Path(a.out) / "scaling.csv")
    print(bench.markdown_table(rows, COLUMNS, HEADERS))


if __name__ == "__main__":
    main()
