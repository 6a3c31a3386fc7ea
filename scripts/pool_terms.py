"""Rule pool_terms: one state's light-transport term weights, from a subsample of its texels."""
import os
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)
os.environ["NUMBA_NUM_THREADS"] = str(snakemake.threads)

from pilefit.btf import read_btf
from pilefit.fit.tile import pool_terms, write_pool
from pilefit.workflow_config import job_options

opts = job_options(snakemake.params.options, snakemake.threads)  # checked when the workflow was parsed
pooled = pool_terms(read_btf(snakemake.input.btf), opts,
                    progress=lambda done, total: print(f"term weights: {done}/{total} texels fitted"))
write_pool(snakemake.output[0], pooled)
print(f"{snakemake.wildcards.state}: " + ", ".join(
    f"{t} {pooled[t]:.4g} (kept by {100 * pooled['kept_share'][t]:.0f} % of {pooled['texels']} texels"
    + (", unidentified" if pooled["unidentified"][t] else "") + ")" for t in pooled["kept_share"]))
