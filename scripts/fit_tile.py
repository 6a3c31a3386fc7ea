"""Rule fit_tile: the per-tile stage, NDF (eq. 7-8) -> initial guess (eq. 9-12) -> fit (eq. 13-15)."""
import os
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)
os.environ["NUMBA_NUM_THREADS"] = str(snakemake.threads)

import resource

import numpy as np

from pilefit.parallax import open_fitted
from pilefit.fit import fit_block
from pilefit.fit.pool import read_pool
from pilefit.workflow_config import job_options
from pilefit.textures import save_params

opts = job_options(snakemake.params.options, snakemake.threads)  # checked when the workflow was parsed
x0, y0, w, h = snakemake.params.tile
timings = {}
pooled = read_pool(snakemake.input.pool) if "pool" in snakemake.input.keys() else None  # the state's pooled estimates
btf = open_fitted(snakemake.input.btf, snakemake.input.get("height"))  # through the height map when registered
print(f"fitting {btf!r}")
params = fit_block(btf, x0, y0, w, h, opts, timings=timings, pooled=pooled)
save_params(snakemake.output[0], params)
psnr = np.asarray(params.get("psnr", np.nan))
# the job's own peak memory and CPU time (the benchmark: file samples them every 30 s after 15 s)
use = resource.getrusage(resource.RUSAGE_SELF)
print(f"tile x0={x0} y0={y0} {w}x{h}: median PSNR {np.nanmedian(psnr):.2f} dB; "
      + ", ".join(f"{k} {v:.2f} s" for k, v in timings.items())
      + f"; peak RSS {use.ru_maxrss / 1024:.0f} MiB, CPU {use.ru_utime + use.ru_stime:.2f} s")
