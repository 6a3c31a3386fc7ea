"""Rule export_gltf: the glTF 2.0 approximation of a state's texture, with its error map."""
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

import numpy as np

from pilefit.gltf.export import export_gltf

out = export_gltf(snakemake.input[0], snakemake.output.gltf, log=print)
err = out["result"]["error_db"]
print(f"{snakemake.output.gltf}: median approximation error {np.median(err):.2f} dB")
