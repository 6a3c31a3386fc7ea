# Stage 4: the SVBRDF texture per state (layout: docs/textures.md), and a PNG preview for the report.

import json


rule export_texture:
    input:
        result("post"),
    output:
        result("texture"),
    params:
        attributes=lambda wc: {"pilefit.dataset": wc.dataset, "pilefit.state": wc.state, "pilefit.preset": config["preset"],
                               "pilefit.options": json.dumps(stage_options("fit"), sort_keys=True),
                               "pilefit.post": json.dumps(plain(config["post"]), sort_keys=True)},
    log:
        log_of("export/{state}"),
    benchmark:
        benchmark_of("export/{state}")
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
        result("texture"),
    output:
        report(
            result("preview"),
            caption="../report/preview.rst",
            category="Textures",
            subcategory="{dataset}",
            labels=state_labels("texture"),
        ),
    log:
        log_of("preview/{state}"),
    benchmark:
        benchmark_of("preview/{state}")
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/preview.py"
