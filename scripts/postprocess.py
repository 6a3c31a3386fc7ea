"""Rule postprocess: section 4.3 per state, then the alignment of the states with each other."""
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

import json

from pilefit.atomic import write_text
from pilefit.post import align_states, postprocess_state
from pilefit.textures import load_params, save_params

conf = snakemake.params.post
states = list(snakemake.params.states)
done, reports = {}, {}
for state, path, direction in zip(states, snakemake.input, snakemake.params.directions):
    params = load_params(path, require=("basis", "sigma"))
    preferred = direction if conf["preferred_direction"] else None
    done[state], reports[state] = postprocess_state(params, preferred_direction=preferred, method=conf["method"])
    print(state, json.dumps(reports[state], default=float))
if conf["align_states"] and len(states) > 1:
    done = align_states(done, order=states)
for state, out, rep in zip(states, snakemake.output.post, snakemake.output.report):
    save_params(out, done[state])
    write_text(rep, json.dumps(reports[state], indent=1, default=float))
