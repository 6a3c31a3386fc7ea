"""Rule export_texture: the SVBRDF texture of SPEC section 2 (multi-channel OpenEXR)."""
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

from pilefit.textures import load_params, write_texture

params = load_params(snakemake.input[0])
write_texture(snakemake.output[0], params, attributes=snakemake.params.attributes, bases="canonical")
print(f"wrote {snakemake.output[0]}: {sorted(params)}")
