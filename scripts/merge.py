"""Rule merge: place the tiles of one state into the full texture (per-texel fits: seam-free)."""
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

from pilefit.fit.validity import validity_warning
from pilefit.textures import POST_INPUTS, load_params, save_params
from pilefit.tiles import merge_tiles

width, height = snakemake.params.size
parts = [(tile, load_params(path)) for tile, path in zip(snakemake.params.tiles, snakemake.input.fits)]
merged = merge_tiles(parts, width, height, where=snakemake.output[0])
# kept on disk: float32 like the textures, the post-processing's inputs as fitted (docs/scaling.md)
save_params(snakemake.output[0], merged, precision="texture", exact=POST_INPUTS)
print(f"merged {len(parts)} tiles into {width}x{height} texels")
dataset, state = snakemake.wildcards.dataset, snakemake.wildcards.state
entry = snakemake.config["datasets"][dataset].get("btf", {}).get(state)
warning = validity_warning(merged, entry["path"] if entry else f"results/{dataset}/btf/{state}.btf")
if warning:  # in the log and on the workflow's own stderr
    print(warning)
    print(f"merge {dataset}/{state}: {warning}", file=sys.__stderr__)
