"""Rule render: flat-patch renders of the fit next to the measured BTF, labelled, with the error."""
import os
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)
os.environ["NUMBA_NUM_THREADS"] = str(snakemake.threads)

from pilefit.diagnostics import plot_render_comparison
from pilefit.parallax import open_fitted
from pilefit.render import direction, render_comparison
from pilefit.textures import load_params

params = load_params(snakemake.input.params)
btf = open_fitted(snakemake.input.btf, snakemake.input.get("height"))  # the data the fit saw
print(f"measured: {btf!r}")
results = []
for light, view in snakemake.params.pairs:  # (theta, phi) in degrees, snapped to measured directions
    result = render_comparison(params, btf, direction(*light), direction(*view))
    print(f"light {light} view {view}: light #{result['light_index']} view #{result['view_index']} "
          f"RMSE {result['rmse']:.4g}")
    results.append(result)
label = "measured (BTF, registered)" if "height" in snakemake.input.keys() else "measured (BTF)"
plot_render_comparison(results, snakemake.output[0], measured_label=label, state=snakemake.wildcards.state)
