"""Rule register: one state's parallax height map (pilefit.parallax.write_height_map)."""
import os
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)
os.environ["NUMBA_NUM_THREADS"] = str(snakemake.threads)

from pilefit.parallax import write_height_map

o = dict(snakemake.params.options)
res = write_height_map(snakemake.input.btf, snakemake.output.height, progress=print,
                       max_tan=o["max_tan"], z_range=(o["z_min"], o["z_max"]), z_step=o["z_step"],
                       window=o["window"], min_confidence=o["min_confidence"], min_gain=o["min_gain"],
                       view_search=o["view_search"], smoothness=o["smoothness"])
print(f"{snakemake.wildcards.state}: plane offset {res['offset']:.3f} texels, tilt {list(res['tilt'])}, "
      f"{res['views_used']} views, model {res['model']}; {res['note']}")
