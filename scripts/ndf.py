"""Rule ndf: the NDF estimate of eq. 7-8 for one tile."""
import os
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)
os.environ["NUMBA_NUM_THREADS"] = str(snakemake.threads)

from pilefit.btf import read_btf
from pilefit.fit import estimate_ndf
from pilefit.fit.options import resolve_options
from pilefit.textures import save_params

opts = resolve_options(None, {**snakemake.params.options, "threads": snakemake.threads})
x0, y0, w, h = snakemake.params.tile
ndf = estimate_ndf(read_btf(snakemake.input.btf), x0, y0, w, h, opts)
save_params(snakemake.output[0], {"ndf": ndf})
print(f"tile x0={x0} y0={y0} {w}x{h}: NDF maps {ndf.shape}")
