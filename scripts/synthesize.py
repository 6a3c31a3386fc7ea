"""Rule synthesize: one state of the built-in synthetic dataset (BTF + ground-truth texture)."""
import os
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)
os.environ["NUMBA_NUM_THREADS"] = str(snakemake.threads)

import shutil
from pathlib import Path

from pilefit.btf import synthesize_dataset

syn = snakemake.params.synthetic
state = snakemake.wildcards.state
# each job works in its own folder (states are independent: seeded by seed and state), then
# moves its two files into place
work = Path(snakemake.output.btf).parent / f".tmp-synth-{state}"
shutil.rmtree(work, ignore_errors=True)
summary = synthesize_dataset(work, width=syn["width"], height=syn["height"], states=[state], seed=syn["seed"],
                             effects=syn["effects"], fabric=syn.get("fabric", "blobs"))
Path(snakemake.output.truth).parent.mkdir(parents=True, exist_ok=True)
os.replace(summary["states"][state]["truth"], snakemake.output.truth)
os.replace(summary["states"][state]["btf"], snakemake.output.btf)
shutil.rmtree(work)
print(f"{state}: {syn['width']}x{syn['height']} texels in {summary['seconds']:.1f} s, fabric {summary['fabric']}, "
      f"effects {summary['effects']}")
