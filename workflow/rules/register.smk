# Opt-in stage between the data and the fit (`register: {enabled: true}`, docs/registration.md):
# per state, the pile's height field estimated from cross-view consistency (a displacement map
# for renderers; with each view's own refined shift, whole texels where the data were shifted by
# whole texels). The tiles read the BTF through it (fitted_inputs() in common.smk): no
# registered copy of the BTF is written. Off by default: the DAG is then the paper's.


rule register:
    """One state's height map (pilefit.parallax.write_height_map)."""
    input:
        btf=result("btf"),
    output:
        height=result("register_height"),
    params:
        # every knob of the estimate: changing one re-registers and re-fits
        options=lambda wc: plain({k: v for k, v in config["register"].items() if k != "enabled"}),
    log:
        log_of("register/{state}"),
    benchmark:
        benchmark_of("register/{state}")
    threads: threads_for("other")
    resources:
        mem_mb=register_mem_mb,
        runtime=30,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/register.py"
