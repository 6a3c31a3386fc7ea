# Stage 2, per tile: one job from the BTF to the fitted parameters. The tile's block is decoded
# once for the NDF (eq. 7-8), the initial guess (eq. 9-12) is computed from it in memory, and the
# pairs are read once for the least squares (eq. 13-15); only the fitted parameters are written
# (temporary: the merge is the state's persistent result). Every tile is its own job, so tiles run
# in parallel; on SLURM the profile bundles them into group jobs (workflow/profiles/slurm).


rule pool_state:
    """One state's pooled estimates (pilefit.fit.pool.pool_state), from a seeded subsample of
    its texels fitted with their own term weights: the light-transport term weights
    (`fit: {terms: ..., term_scope: sample}`), which every tile of the state then fixes, and the
    noise per view zenith angle (`fit: {pair_weights: view_noise}`), by which the tiles draw
    their pairs."""
    input:
        unpack(fitted_inputs),
    output:
        result("pool"),
    params:
        options=stage_options("fit"),
    log:
        log_of("pool_state/{state}"),
    benchmark:
        benchmark_of("pool_state/{state}")
    threads: threads_for("tile")
    resources:
        mem_mb=pool_mem_mb,
        runtime=pool_runtime_min,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/pool_state.py"


rule fit_tile:
    input:
        unpack(fit_inputs),
    output:
        temp(result("tile_fit")),
    params:
        tile=tile_box,
        # every knob the NDF, the initial guess and the least squares read: changing one re-fits
        options=stage_options("fit"),
    log:
        log_of("fit/{state}/{tile}"),
    benchmark:
        benchmark_of("fit/{state}/{tile}")
    threads: threads_for("tile")
    resources:
        mem_mb=tile_mem_mb,
        runtime=tile_runtime_min,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/fit_tile.py"


rule ndf_maps:
    """Opt-in diagnostic (`diagnostics: {ndf_maps: true}`): a tile's NDF maps, float32, compressed.

    Computed on their own from the BTF: the fit never reads them, so switching them on or off
    re-fits nothing.
    """
    input:
        unpack(fitted_inputs),
    output:
        result("ndf_maps"),
    params:
        tile=tile_box,
        options=stage_options("ndf"),
    log:
        log_of("ndf/{state}/{tile}"),
    benchmark:
        benchmark_of("ndf/{state}/{tile}")
    threads: threads_for("tile")
    resources:
        mem_mb=tile_mem_mb,
        runtime=tile_runtime_min,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/ndf.py"
