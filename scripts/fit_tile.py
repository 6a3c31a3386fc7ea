"""Rule fit_tile: the least-squares fit of eq. 13-15 for one tile."""
import os
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)
os.environ["NUMBA_NUM_THREADS"] = str(snakemake.threads)

import numpy as np

from pilefit.btf import read_btf
from pilefit.fit import fit_tile
from pilefit.fit.options import resolve_options
from pilefit.textures import load_params, save_params

opts = resolve_options(None, {**snakemake.params.options, "threads": snakemake.threads})
x0, y0, w, h = snakemake.params.tile
init = load_params(snakemake.input.init)
params = fit_tile(read_btf(snakemake.input.btf), x0, y0, w, h, init, opts)
save_params(snakemake.output[0], params)
psnr = np.asarray(params.get("psnr", np.nan))
print(f"tile x0={x0} y0={y0} {w}x{h}: median PSNR {np.nanmedian(psnr):.2f} dB")
