# Stage 2: per tile, NDF estimate (eq. 7-8) -> initial guess (eq. 9-12) -> least squares (eq. 13-15).
# Every tile is its own job, so tiles run in parallel; the knobs each stage reads are its params,
# so changing one re-runs that stage and the ones after it, nothing before.


rule ndf:
    input:
        btf=btf_of,
    output:
        "results/{dataset}/tiles/{state}/{tile}.ndf.npz",
    params:
        tile=lambda wc: parse_tile(wc.tile),
        options=stage_options("ndf"),
    log:
        "results/{dataset}/logs/ndf/{state}/{tile}.log",
    benchmark:
        "results/{dataset}/benchmarks/ndf/{state}/{tile}.tsv"
    threads: threads_for("tile")
    resources:
        mem_mb=1500,
        runtime=30,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/ndf.py"


rule initial_guess:
    input:
        btf=btf_of,
        ndf="results/{dataset}/tiles/{state}/{tile}.ndf.npz",
    output:
        "results/{dataset}/tiles/{state}/{tile}.init.npz",
    params:
        tile=lambda wc: parse_tile(wc.tile),
        options=stage_options("init"),
    log:
        "results/{dataset}/logs/init/{state}/{tile}.log",
    benchmark:
        "results/{dataset}/benchmarks/init/{state}/{tile}.tsv"
    threads: threads_for("tile")
    resources:
        mem_mb=1500,
        runtime=30,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/initial_guess.py"


rule fit_tile:
    input:
        btf=btf_of,
        init="results/{dataset}/tiles/{state}/{tile}.init.npz",
    output:
        temp("results/{dataset}/tiles/{state}/{tile}.fit.npz"),
    params:
        tile=lambda wc: parse_tile(wc.tile),
        options=stage_options("fit"),
    log:
        "results/{dataset}/logs/fit/{state}/{tile}.log",
    benchmark:
        "results/{dataset}/benchmarks/fit/{state}/{tile}.tsv"
    threads: threads_for("tile")
    resources:
        mem_mb=2000,
        runtime=120,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/fit_tile.py"
