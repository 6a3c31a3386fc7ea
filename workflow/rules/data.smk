# Stage 1: the measured (or synthesised) BTF of every state -> results/{dataset}/btf/{state}.btf


rule synthesize:
    """One state of the built-in synthetic dataset, with its ground truth."""
    output:
        btf="results/{dataset}/btf/{state}.btf",
        truth="results/{dataset}/btf/truth/{state}.exr",
    params:
        synthetic=lambda wc: plain(config["datasets"][wc.dataset]["synthetic"]),
    log:
        "results/{dataset}/logs/synthesize/{state}.log",
    benchmark:
        "results/{dataset}/benchmarks/synthesize/{state}.tsv"
    threads: threads_for("other")
    resources:
        mem_mb=3000,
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
        "results/{dataset}/btf/{state}.btf",
    log:
        "results/{dataset}/logs/import/{state}.log",
    benchmark:
        "results/{dataset}/benchmarks/import/{state}.tsv"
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
