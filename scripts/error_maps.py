"""Rule error_maps: fitted parameters against the synthetic ground truth (figure + table)."""
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

import os

from pilefit import diagnostics
from pilefit.textures import load_params, read_texture

params = load_params(snakemake.input.params)
truth = read_texture(snakemake.input.truth)
truth.pop("_attributes", None)
diagnostics.plot_error_maps(params, truth, snakemake.output.png)
summary = diagnostics.error_summary(diagnostics.parameter_errors(params, truth))
tmp = f"{snakemake.output.tsv}.tmp-{os.getpid()}"
with open(tmp, "w") as f:
    f.write("quantity\tmedian\tp95\tmax\n")
    for key in sorted(summary):
        f.write(f"{key}\t{summary[key]['median']:.6g}\t{summary[key]['p95']:.6g}\t{summary[key]['max']:.6g}\n")
os.replace(tmp, snakemake.output.tsv)
print(summary)
