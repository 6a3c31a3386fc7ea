"""Rules psnr_map, ellipsoid_glyphs, tangent_field, before_after, histograms, terms_map (one figure
of one state, plus the interactive scene of the PyVista ones) and state_summary (the page across states)."""
import sys

sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

from pilefit import diagnostics
from pilefit.atomic import write_text
from pilefit.textures import load_params

rule = snakemake.rule
out = snakemake.output
if rule == "state_summary":
    errors = dict(zip(snakemake.params.states, snakemake.input.errors)) if snakemake.input.errors else {}
    rows = {}
    for state, path in zip(snakemake.params.states, snakemake.input.params):
        err = diagnostics.read_errors_tsv(errors[state]) if state in errors else None
        rows[state] = diagnostics.state_summary(load_params(path), err)
    links = {s: [(label, f"{s}/{name}.html") for label, name in snakemake.params.scenes] for s in rows}
    heights = dict(zip(snakemake.params.states, snakemake.input.heights))
    pools = dict(zip(snakemake.params.states, snakemake.input.pools))
    detected = {s: diagnostics.detection_lines(pools.get(s), heights.get(s)) for s in rows}
    for s, lines in detected.items():
        print(f"{s}: " + " | ".join(lines))
    write_text(out.html, diagnostics.summary_html(rows, snakemake.wildcards.dataset, links, detected))
    write_text(out.tsv, diagnostics.summary_tsv(rows))
elif rule == "before_after":
    diagnostics.plot_before_after(load_params(snakemake.input.before), load_params(snakemake.input.after), out.png,
                                  state=snakemake.wildcards.state)
else:
    params = load_params(snakemake.input[0])
    state = snakemake.wildcards.state
    if rule == "psnr_map":
        diagnostics.plot_psnr_map(params, out.png, html=out.html, state=state)
    elif rule == "ellipsoid_glyphs":
        diagnostics.plot_ellipsoid_glyphs(params, out.png, stride=snakemake.params.stride, html=out.html, state=state)
    elif rule == "histograms":
        diagnostics.plot_histograms(params, out.png, state=state)
    elif rule == "tangent_field":
        diagnostics.plot_tangent_field(params, out.png, stride=snakemake.params.stride, html=out.html, state=state)
    elif rule == "terms_map":
        diagnostics.plot_terms_map(params, out.png, requested=snakemake.params.terms,
                                   selection=snakemake.params.selection, state=state)
    else:
        raise ValueError(f"scripts/diagnostics.py does not handle rule {rule!r}")
print(f"wrote {', '.join(map(str, out))}")
