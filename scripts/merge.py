"""Rule merge: place the tiles of one state into the full texture (per-texel fits: seam-free)."""
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

from pilefit.textures import POST_INPUTS, load_params, save_params
from pilefit.tiles import merge_tiles

width, height = snakemake.params.size
parts = [(tile, load_params(path)) for tile, path in zip(snakemake.params.tiles, snakemake.input.fits)]
# kept on disk: float32 like the textures, the post-processing's inputs as fitted (docs/scaling.md)
save_params(snakemake.output[0], merge_tiles(parts, width, height, where=snakemake.output[0]),
            precision="texture", exact=POST_INPUTS)
print(f"merged {len(parts)} tiles into {width}x{height} texels")
