"""Rule compare_renderers: one scene in every installed renderer, side by side with the differences."""
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

import tempfile
from pathlib import Path

from pilefit.crossrender import run
from pilefit.textures import read_texture

texture = snakemake.input[0]
H, W = read_texture(texture, require=("kd",))["kd"].shape[:2]
crop = min(48, H, W)
with tempfile.TemporaryDirectory() as work:
    cases, rows, res = run.compare(work, 64, texture, crop=crop, js_dir=snakemake.params.js_dir, log=print)
    run.save(Path(snakemake.output.json).parent, cases, rows, res,
             real_title=f"{snakemake.params.state}, {crop} x {crop} crop")
for r in rows:
    print(f"{r['case']}: {r['renderer']} against {r['reference']}: log corr {r['log_corr']:.4f}, "
          f"highlight {r['angle_deg']:.1f} deg")
