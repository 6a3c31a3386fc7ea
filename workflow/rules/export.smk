# Stage 4: the SVBRDF texture per state (layout: docs/textures.md), and a PNG preview for the report.

import json


rule export_texture:
    input:
        "results/{dataset}/post/{state}.npz",
    output:
        "results/{dataset}/svbrdf/{state}.exr",
    params:
        attributes=lambda wc: {"pilefit.dataset": wc.dataset, "pilefit.state": wc.state, "pilefit.preset": config["preset"],
                               "pilefit.options": json.dumps(stage_options("fit"), sort_keys=True),
                               "pilefit.post": json.dumps(plain(config["post"]), sort_keys=True)},
    log:
        "results/{dataset}/logs/export/{state}.log",
    benchmark:
        "results/{dataset}/benchmarks/export/{state}.tsv"
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/export_texture.py"


rule preview:
    input:
        "results/{dataset}/svbrdf/{state}.exr",
    output:
        report(
            "results/{dataset}/svbrdf/{state}.png",
            caption="../report/preview.rst",
            category="Textures",
            subcategory="{dataset}",
            labels={"dataset": "{dataset}", "state": "{state}", "figure": "texture"},
        ),
    log:
        "results/{dataset}/logs/preview/{state}.log",
    benchmark:
        "results/{dataset}/benchmarks/preview/{state}.tsv"
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/preview.py"
