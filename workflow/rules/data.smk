# Stage 1: the measured (or synthesised) BTF of every state -> results/{dataset}/btf/{state}.btf


rule synthesize:
    """One state of the built-in synthetic dataset, with its ground truth."""
    output:
        btf=result("btf"),
        truth=result("truth"),
    params:
        synthetic=lambda wc: plain(config["datasets"][wc.dataset]["synthetic"]),
    log:
        log_of("synthesize/{state}"),
    benchmark:
        benchmark_of("synthesize/{state}")
    threads: threads_for("other")
    resources:
        mem_mb=synth_mem_mb,
        runtime=20,
    wildcard_constraints:
        dataset=dataset_names_regex("synthetic"),
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/synthesize.py"


rule import_btf:
    """Link a measured state's .btf file into the results tree (the header was checked at parse time)."""
    input:
        lambda wc: config["datasets"][wc.dataset]["btf"][wc.state]["path"],
    output:
        result("btf"),
    log:
        log_of("import/{state}"),
    benchmark:
        benchmark_of("import/{state}")
    localrule: True  # a symlink: never a cluster job
    threads: 1
    resources:
        mem_mb=200,
        runtime=5,
    wildcard_constraints:
        dataset=dataset_names_regex("btf"),
    conda:
        "../envs/pilefit.yaml"
    shell:
        "ln -sfn \"$(realpath {input:q})\" {output:q} 2> {log:q}"
