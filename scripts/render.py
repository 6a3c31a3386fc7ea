"""Rule render: flat-patch renders of the fit next to the measured BTF, with the error image."""
import os
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)
os.environ["NUMBA_NUM_THREADS"] = str(snakemake.threads)

import numpy as np

from pilefit.btf import read_btf
from pilefit.render import comparison_image, direction, render_comparison, write_png
from pilefit.textures import load_params

params = load_params(snakemake.input.params)
btf = read_btf(snakemake.input.btf)
rows = []
for light, view in snakemake.params.pairs:  # (theta, phi) in degrees, snapped to measured directions
    result = render_comparison(params, btf, direction(*light), direction(*view))
    print(f"light {light} view {view}: light #{result['light_index']} view #{result['view_index']} "
          f"RMSE {result['rmse']:.4g}")
    panel = comparison_image(result)
    zoom = max(1, 256 // panel.shape[0])  # nearest-neighbour zoom: one texel = zoom x zoom pixels
    rows.append(panel.repeat(zoom, axis=0).repeat(zoom, axis=1))
gap = np.full((4, rows[0].shape[1], 3), 255, np.uint8)
write_png(snakemake.output[0], np.concatenate([r if i == 0 else np.concatenate([gap, r]) for i, r in enumerate(rows)]))
