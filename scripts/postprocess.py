"""Rule postprocess: section 4.3 per state, then the alignment of the states with each other."""
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

import json

from pilefit.atomic import write_text
from pilefit.post import postprocess_states
from pilefit.textures import load_params, save_params

states = list(snakemake.params.states)
params = {s: load_params(p, require=("basis", "sigma")) for s, p in zip(states, snakemake.input)}
done, reports = postprocess_states(params, dict(zip(states, snakemake.params.directions)),
                                   snakemake.params.post, order=states)
for state, src, out, rep in zip(states, snakemake.input, snakemake.output.post, snakemake.output.report):
    print(state, json.dumps(reports[state], default=float))
    # the channels the post-processing passed through stay in the fit file (docs/scaling.md)
    save_params(out, done[state], precision="texture", base=src)
    write_text(rep, json.dumps(reports[state], indent=1, default=float))
