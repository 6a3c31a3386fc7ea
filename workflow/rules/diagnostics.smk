# Stage 5: diagnostics per state (PyVista off-screen and matplotlib), the page across states,
# and the report entries. The PyVista figures (PSNR map, glyphs, tangent field) also write an
# interactive scene (<kind>.html, self-contained, works offline) that the report captions link.




rule psnr_map:
    input:
        "results/{dataset}/post/{state}.npz",
    output:
        png=report_png("psnr", "PSNR maps", "psnr"),
        html="results/{dataset}/diagnostics/{state}/psnr.html",
    log:
        "results/{dataset}/logs/diagnostics/{state}/psnr.log",
    benchmark:
        "results/{dataset}/benchmarks/diagnostics/{state}/psnr.tsv"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/diagnostics.py"


rule ellipsoid_glyphs:
    input:
        "results/{dataset}/post/{state}.npz",
    output:
        png=report_png("glyphs", "SGGX ellipsoid glyphs", "glyphs"),
        html="results/{dataset}/diagnostics/{state}/glyphs.html",
    params:
        stride=config["diagnostics"]["glyph_stride"],
    log:
        "results/{dataset}/logs/diagnostics/{state}/glyphs.log",
    benchmark:
        "results/{dataset}/benchmarks/diagnostics/{state}/glyphs.tsv"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/diagnostics.py"


rule tangent_field:
    input:
        "results/{dataset}/post/{state}.npz",
    output:
        png=report_png("tangents", "Tangent fields", "tangents"),
        html="results/{dataset}/diagnostics/{state}/tangents.html",
    params:
        stride=config["diagnostics"]["glyph_stride"],
    log:
        "results/{dataset}/logs/diagnostics/{state}/tangents.log",
    benchmark:
        "results/{dataset}/benchmarks/diagnostics/{state}/tangents.tsv"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/diagnostics.py"


rule before_after:
    input:
        before="results/{dataset}/fit/{state}.npz",
        after="results/{dataset}/post/{state}.npz",
    output:
        png=report_png("before_after", "Post-processing", "before_after"),
    log:
        "results/{dataset}/logs/diagnostics/{state}/before_after.log",
    benchmark:
        "results/{dataset}/benchmarks/diagnostics/{state}/before_after.tsv"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/diagnostics.py"


rule error_maps:
    """Against the ground truth of the synthetic dataset."""
    input:
        params="results/{dataset}/post/{state}.npz",
        truth="results/{dataset}/btf/truth/{state}.exr",
    output:
        png=report_png("errors", "Errors against the ground truth", "errors"),
        # the numbers are shown in the report by the page across states (rule state_summary)
        tsv="results/{dataset}/diagnostics/{state}/errors.tsv",
    log:
        "results/{dataset}/logs/diagnostics/{state}/errors.log",
    benchmark:
        "results/{dataset}/benchmarks/diagnostics/{state}/errors.tsv"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/error_maps.py"


rule render:
    """Flat-patch render of the fit next to the measured BTF, with the error image."""
    input:
        params="results/{dataset}/post/{state}.npz",
        btf="results/{dataset}/btf/{state}.btf",
    output:
        report_png("render", "Renders", "render"),
    params:
        pairs=config["diagnostics"]["render_pairs"],
    log:
        "results/{dataset}/logs/diagnostics/{state}/render.log",
    benchmark:
        "results/{dataset}/benchmarks/diagnostics/{state}/render.tsv"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=20,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/render.py"


rule histograms:
    input:
        "results/{dataset}/post/{state}.npz",
    output:
        png=report_png("histograms", "Parameter histograms", "histograms"),
    log:
        "results/{dataset}/logs/diagnostics/{state}/histograms.log",
    benchmark:
        "results/{dataset}/benchmarks/diagnostics/{state}/histograms.tsv"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/diagnostics.py"


rule state_summary:
    """The page across states: PSNR, valid, converged, model counts, errors against the truth."""
    input:
        params=lambda wc: [f"results/{wc.dataset}/post/{s}.npz" for s in dataset_states(wc.dataset)],
        errors=lambda wc: (
            [f"results/{wc.dataset}/diagnostics/{s}/errors.tsv" for s in dataset_states(wc.dataset)]
            if dataset_kind(wc.dataset) == "synthetic"
            else []
        ),
    output:
        html=report(
            "results/{dataset}/diagnostics/summary.html",
            caption="../report/summary.rst",
            category="Summary across states",
            subcategory="{dataset}",
            labels={"dataset": "{dataset}", "figure": "table"},
        ),
        tsv="results/{dataset}/diagnostics/summary.tsv",
    params:
        states=lambda wc: dataset_states(wc.dataset),
        scenes=[["PSNR", "psnr"], ["glyphs", "glyphs"], ["tangents", "tangents"]],
    log:
        "results/{dataset}/logs/diagnostics/summary.log",
    benchmark:
        "results/{dataset}/benchmarks/diagnostics/summary.tsv"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/diagnostics.py"
