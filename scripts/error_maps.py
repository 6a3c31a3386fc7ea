"""Rule error_maps: fitted parameters against the synthetic ground truth (figure + table)."""
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

from pilefit import diagnostics
from pilefit.atomic import write_text
from pilefit.textures import load_params, read_texture

params = load_params(snakemake.input.params)
truth = read_texture(snakemake.input.truth)
truth.pop("_attributes", None)
diagnostics.plot_error_maps(params, truth, snakemake.output.png, state=snakemake.wildcards.state)
summary = diagnostics.error_summary(diagnostics.parameter_errors(params, truth))
rows = [f"{k}\t{summary[k]['median']:.6g}\t{summary[k]['p95']:.6g}\t{summary[k]['max']:.6g}\n" for k in sorted(summary)]
write_text(snakemake.output.tsv, "quantity\tmedian\tp95\tmax\n" + "".join(rows))
print(summary)
