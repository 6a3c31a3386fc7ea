"""Rule initial_guess: eq. 9-12 from the tile's NDF maps."""
import os
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)
os.environ["NUMBA_NUM_THREADS"] = str(snakemake.threads)

from pilefit.btf import read_btf
from pilefit.fit import initial_guess
from pilefit.fit.options import resolve_options
from pilefit.textures import load_params, save_params

opts = resolve_options(None, {**snakemake.params.options, "threads": snakemake.threads})
x0, y0, w, h = snakemake.params.tile
ndf = load_params(snakemake.input.ndf, require=("ndf",))["ndf"]
params = initial_guess(ndf, read_btf(snakemake.input.btf), x0, y0, w, h, opts)
save_params(snakemake.output[0], params)
print(f"tile x0={x0} y0={y0} {w}x{h}: initial guess {sorted(params)}")
