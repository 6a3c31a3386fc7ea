"""Rule register: one state's parallax height map (pilefit.parallax.write_height_map), kept where a
subsample fit through it gains (pilefit.fit.register_check)."""
import os
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)
os.environ["NUMBA_NUM_THREADS"] = str(snakemake.threads)

from pilefit.fit.register_check import registration_steps
from pilefit.parallax import write_height_map

estimate_kw, select = registration_steps(snakemake.params.options)
res = write_height_map(snakemake.input.btf, snakemake.output.height, progress=print, select=select,
                       **estimate_kw)
print(f"{snakemake.wildcards.state}: model {res['model']}, plane offset {res['offset']:.3f} texels, tilt "
      f"{res['tilt'][0]:+.4f} {res['tilt'][1]:+.4f}, {res['views_used']} views voting")
