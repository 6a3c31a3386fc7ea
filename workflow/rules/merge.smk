# Stage 3: merge the tiles of a state into one parameter set, then post-process (section 4.3)
# every state and align the states with each other.


rule merge:
    """Place every tile's texels at their position: per-texel fits make this seam-free."""
    input:
        fits=lambda wc: tile_fits(wc, tiles(wc.dataset)),
    output:
        result("fit"),
    params:
        tiles=lambda wc: tile_boxes(wc.dataset, tiles(wc.dataset)),
        size=lambda wc: PIPELINE.dataset_size(wc.dataset),
        # provenance, and the trigger that re-fits the (temporary, already deleted) tiles when
        # a fitting knob changes; the merge itself reads none
        options=stage_options("fit"),
    log:
        log_of("merge/{state}"),
    benchmark:
        benchmark_of("merge/{state}")
    # a few seconds of copying small arrays: on a cluster it runs on the submitting node
    localrule: True
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/merge.py"


rule postprocess:
    """Sort and flip the bases of every state, then align the states (all states in one job)."""
    input:
        [result("fit", state=s) for s in STATES_RUN],
    output:
        post=[result("post", state=s) for s in STATES_RUN],
        report=[result("post_report", state=s) for s in STATES_RUN],
    params:
        states=STATES_RUN,
        directions=lambda wc: [PIPELINE.state_direction(wc.dataset, s) for s in STATES_RUN],
        post=plain(config["post"]),
    log:
        log_of("postprocess"),
    benchmark:
        benchmark_of("postprocess")
    threads: threads_for("other")
    resources:
        mem_mb=2000,
        runtime=10,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/postprocess.py"


rule region:
    """A target for part of a state: the fitted texels of a region, fitting only the tiles it touches."""
    input:
        fits=lambda wc: tile_fits(wc, tiles_overlapping(wc.dataset, wc.region)),
    output:
        result("region"),
    params:
        tiles=lambda wc: tile_boxes(wc.dataset, tiles_overlapping(wc.dataset, wc.region)),
        region=lambda wc: parse_tile(wc.region),
        options=stage_options("fit"),
    log:
        log_of("region/{state}/{region}"),
    benchmark:
        benchmark_of("region/{state}/{region}")
    localrule: True
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/region.py"
