# Stage 5: diagnostics per state (PyVista off-screen and matplotlib) and the report entries.


rule psnr_map:
    input:
        "results/{dataset}/post/{state}.npz",
    output:
        report_png("psnr", "PSNR maps", "psnr"),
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
        report_png("glyphs", "SGGX ellipsoid glyphs", "glyphs"),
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
        report_png("tangents", "Tangent fields", "tangents"),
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
        report_png("before_after", "Post-processing", "before_after"),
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
        tsv=report(
            "results/{dataset}/diagnostics/{state}/errors.tsv",
            caption="../report/errors_table.rst",
            category="Errors against the ground truth",
            subcategory="{dataset}",
            labels={"dataset": "{dataset}", "state": "{state}", "figure": "error table"},
        ),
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
        report_png("histograms", "Parameter histograms", "histograms"),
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
