"""Rule region: the fitted texels of a region of one state, as an EXR texture."""
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

from pilefit.textures import load_params, write_texture
from pilefit.tiles import crop_region

parts = [(tile, load_params(path)) for tile, path in zip(snakemake.params.tiles, snakemake.input.fits)]
params = crop_region(parts, snakemake.params.region, where=snakemake.output[0])
write_texture(snakemake.output[0], params, attributes={"region": snakemake.wildcards.region}, bases="raw")
