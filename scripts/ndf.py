"""Rule ndf_maps (diagnostic, opt-in): the NDF maps of eq. 7-8 of one tile, float32, compressed."""
import os
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)
os.environ["NUMBA_NUM_THREADS"] = str(snakemake.threads)

from pilefit.parallax import open_fitted
from pilefit.fit import estimate_ndf
from pilefit.fit.ndf import save_ndf_maps
from pilefit.workflow_config import job_options

opts = job_options(snakemake.params.options, snakemake.threads)  # checked when the workflow was parsed
x0, y0, w, h = snakemake.params.tile
ndf = estimate_ndf(open_fitted(snakemake.input.btf, snakemake.input.get("height")), x0, y0, w, h, opts)
save_ndf_maps(snakemake.output[0], ndf, (x0, y0, w, h))
print(f"tile x0={x0} y0={y0} {w}x{h}: NDF maps {ndf.shape}")
