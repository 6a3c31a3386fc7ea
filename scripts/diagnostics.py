"""Rules psnr_map, ellipsoid_glyphs, tangent_field, before_after, histograms: one figure of one state."""
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

from pilefit import diagnostics
from pilefit.textures import load_params

out = snakemake.output[0]
rule = snakemake.rule
if rule == "before_after":
    diagnostics.plot_before_after(load_params(snakemake.input.before), load_params(snakemake.input.after), out)
else:
    params = load_params(snakemake.input[0])
    if rule == "psnr_map":
        diagnostics.plot_psnr_map(params, out)
    elif rule == "ellipsoid_glyphs":
        diagnostics.plot_ellipsoid_glyphs(params, out, stride=snakemake.params.stride)
    elif rule == "histograms":
        diagnostics.plot_histograms(params, out)
    elif rule == "tangent_field":
        diagnostics.plot_tangent_field(params, out, stride=snakemake.params.stride)
    else:
        raise ValueError(f"scripts/diagnostics.py does not handle rule {rule!r}")
print(f"wrote {out}")
