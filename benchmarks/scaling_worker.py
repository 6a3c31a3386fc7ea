"""One scaling measurement in a fresh process (started by ``benchmarks/scaling.py``).

``python benchmarks/scaling_worker.py JOB_JSON`` fits ``job['region']`` of ``job['btf']`` with
``job['preset']`` (``job['tile']`` x ``job['tile']`` tiles) and prints one JSON line: wall and CPU
seconds, the resident memory after loading the compiled kernels (``base_mib``) and at the end
(``peak_mib``), the tracemalloc peak of the same fit run again (``traced_mib``, ``traced_s``).
It imports only what a fit job imports, so its memory is the fit's; the parent sets the thread
counts (``NUMBA_NUM_THREADS`` ...) in its environment.
"""

from __future__ import annotations

import json
import sys
import time
import tracemalloc

import numpy as np

from pilefit.btf import read_btf
from pilefit.fit import fit_btf, resolve_options


def peak_rss_mib():
    """Peak resident memory of this process, MiB: ``VmHWM`` of ``/proc/self/status``.

    (``ru_maxrss`` is not used: Linux carries it over ``execve``, so a worker started by a big
    parent would report the parent's peak.) NaN where /proc is unavailable.
    """
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return float("nan")


def worker(job):
    """Fit ``job['region']`` of ``job['btf']``; print a JSON line of seconds and memory."""
    btf = read_btf(job["btf"])
    opts = resolve_options(job["preset"], {"threads": job["threads"], "seed": job["seed"]})
    fit_btf(btf, opts, tile=1, region=(0, 0, 1, 1))  # load the compiled kernels (not timed)
    base = peak_rss_mib()
    if job.get("start_at"):  # concurrent jobs start together
        time.sleep(max(0.0, job["start_at"] - time.time()))
    t_start = time.time()
    t0, c0 = time.perf_counter(), time.process_time()
    params, timings = fit_btf(btf, opts, tile=job["tile"], region=tuple(job["region"]))
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    t_end = time.time()
    peak = peak_rss_mib()
    traced = float("nan")
    if job.get("trace", True):  # the same fit again under tracemalloc: NumPy peak, and its overhead
        tracemalloc.start()
        t1 = time.perf_counter()
        fit_btf(btf, opts, tile=job["tile"], region=tuple(job["region"]))
        traced_s = time.perf_counter() - t1
        traced = tracemalloc.get_traced_memory()[1] / 2 ** 20
        tracemalloc.stop()
    print(json.dumps({"seconds": dt, "cpu_s": dc, "base_mib": base, "peak_mib": peak, "traced_mib": traced,
                      "traced_s": traced_s if job.get("trace", True) else float("nan"),
                      "t_start": t_start, "t_end": t_end, "timings": timings, "psnr_median": float(
                          np.median(params["psnr"]))}))


if __name__ == "__main__":
    worker(json.loads(sys.argv[1]))
