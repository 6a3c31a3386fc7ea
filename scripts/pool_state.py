"""Rule pool_state: one state's pooled estimates (term weights, view noise) from a subsample of its texels."""
import os
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)
os.environ["NUMBA_NUM_THREADS"] = str(snakemake.threads)

from pilefit.parallax import open_fitted
from pilefit.fit.pool import describe_pool, write_pool
from pilefit.fit.state import pool_state
from pilefit.workflow_config import job_options

opts = job_options(snakemake.params.options, snakemake.threads)  # checked when the workflow was parsed
pooled = pool_state(open_fitted(snakemake.input.btf, snakemake.input.get("height")), opts,
                    progress=lambda done, total: print(f"subsample: {done}/{total} texels fitted"))
write_pool(snakemake.output[0], pooled)
print(f"{snakemake.wildcards.state}: {describe_pool(pooled)}")
