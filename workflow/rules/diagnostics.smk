# Stage 5: diagnostics per state (PyVista off-screen and matplotlib), the page across states,
# and the report entries. The PyVista figures (PSNR map, glyphs, tangent field) also write an
# interactive scene (<kind>.html, self-contained, works offline) that the report captions link.




rule psnr_map:
    input:
        result("post"),
    output:
        png=report_png("psnr", "PSNR maps", "psnr"),
        html=result("scene", figure="psnr"),
    log:
        log_of("diagnostics/{state}/psnr"),
    benchmark:
        benchmark_of("diagnostics/{state}/psnr")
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
        result("post"),
    output:
        png=report_png("glyphs", "SGGX ellipsoid glyphs", "glyphs"),
        html=result("scene", figure="glyphs"),
    params:
        stride=config["diagnostics"]["glyph_stride"],
    log:
        log_of("diagnostics/{state}/glyphs"),
    benchmark:
        benchmark_of("diagnostics/{state}/glyphs")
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
        result("post"),
    output:
        png=report_png("tangents", "Tangent fields", "tangents"),
        html=result("scene", figure="tangents"),
    params:
        stride=config["diagnostics"]["glyph_stride"],
    log:
        log_of("diagnostics/{state}/tangents"),
    benchmark:
        benchmark_of("diagnostics/{state}/tangents")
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
        before=result("fit"),
        after=result("post"),
    output:
        png=report_png("before_after", "Post-processing", "before_after"),
    log:
        log_of("diagnostics/{state}/before_after"),
    benchmark:
        benchmark_of("diagnostics/{state}/before_after")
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
        params=result("post"),
        truth=result("truth"),
    output:
        png=report_png("errors", "Errors against the ground truth", "errors"),
        # the numbers are shown in the report by the page across states (rule state_summary)
        tsv=result("errors"),
    log:
        log_of("diagnostics/{state}/errors"),
    benchmark:
        benchmark_of("diagnostics/{state}/errors")
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/error_maps.py"


rule render:
    """Flat-patch render of the fit next to the measured BTF (read through the height map with
    `register: {enabled: true}`: the data the fit saw), with the error image."""
    input:
        unpack(fitted_inputs),
        params=result("post"),
    output:
        report_png("render", "Renders", "render"),
    params:
        pairs=config["diagnostics"]["render_pairs"],
    log:
        log_of("diagnostics/{state}/render"),
    benchmark:
        benchmark_of("diagnostics/{state}/render")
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
        result("post"),
    output:
        png=report_png("histograms", "Parameter histograms", "histograms"),
    log:
        log_of("diagnostics/{state}/histograms"),
    benchmark:
        benchmark_of("diagnostics/{state}/histograms")
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/diagnostics.py"


rule terms_map:
    """Which light-transport terms each texel kept, and their values: only in the diagnostics
    targets when the fit has terms (`fit: {terms: ...}` other than none, fit_has_terms())."""
    input:
        result("post"),
    output:
        png=report_png("terms", "Light-transport terms", "terms"),
    params:
        terms=PIPELINE.options["terms"],
        selection=PIPELINE.options["term_selection"],
    log:
        log_of("diagnostics/{state}/terms"),
    benchmark:
        benchmark_of("diagnostics/{state}/terms")
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/diagnostics.py"


rule state_summary:
    """The page across states: PSNR, valid, converged, model counts, errors against the truth, and
    what the detection switched on per state and why (registration, terms, view-noise pairs)."""
    input:
        params=lambda wc: [result("post", dataset=wc.dataset, state=s) for s in dataset_states(wc.dataset)],
        errors=lambda wc: (
            [result("errors", dataset=wc.dataset, state=s) for s in dataset_states(wc.dataset)]
            if dataset_kind(wc.dataset) == "synthetic"
            else []
        ),
        # what the detection switched on and why (the register stage's height maps, the pools' decisions)
        heights=lambda wc: (
            [result("register_height", dataset=wc.dataset, state=s) for s in dataset_states(wc.dataset)]
            if config["register"]["enabled"]
            else []
        ),
        pools=lambda wc: (
            [result("pool", dataset=wc.dataset, state=s) for s in dataset_states(wc.dataset)]
            if PIPELINE.needs_pool()
            else []
        ),
    output:
        html=report(
            result("summary"),
            caption="../report/summary.rst",
            category="Summary across states",
            subcategory="{dataset}",
            labels={"dataset": "{dataset}", "figure": "table"},
        ),
        tsv=result("summary_table"),
    params:
        states=lambda wc: dataset_states(wc.dataset),
        scenes=[["PSNR", "psnr"], ["glyphs", "glyphs"], ["tangents", "tangents"]],
    log:
        log_of("diagnostics/summary"),
    benchmark:
        benchmark_of("diagnostics/summary")
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/diagnostics.py"
