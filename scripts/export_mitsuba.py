"""Rule export_mitsuba: the Mitsuba 3 scene of a state's texture and its sphere beside pilefit's."""
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

from pilefit.mitsuba.compare import sphere_comparison
from pilefit.mitsuba.export import export_scene
from pilefit.textures import read_texture

export_scene(snakemake.input[0], snakemake.output.scene)
params = read_texture(snakemake.input[0])
p = snakemake.params
rel = sphere_comparison(params, snakemake.output.scene, snakemake.output.figure, size=p.size, spp=p.spp,
                        title=f"{snakemake.wildcards.state}: ")
print(f"{snakemake.output.scene}: sphere rel. RMSE against pilefit render {rel:.4f}")
