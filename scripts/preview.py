"""Rule preview: PNG preview of an SVBRDF texture (the report shows PNG, not EXR)."""
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

from pilefit import diagnostics
from pilefit.textures import read_texture

params = read_texture(snakemake.input[0])
params.pop("_attributes", None)
diagnostics.texture_preview(params, snakemake.output[0], state=snakemake.wildcards.state)
