# Opt-in stage between the data and the fit (`register: {enabled: true}`, docs/registration.md):
# per state, the pile's height field estimated from cross-view consistency (a displacement map
# for renderers; with each view's own refined shift, whole texels where the data were shifted by
# whole texels) and the BTF with every view resampled by it, which the tiles are then fitted to
# (fitted_btf() in common.smk). Off by default: the DAG is then the paper's.


rule register:
    """One state's height map and registered BTF (pilefit.register.register_btf_file)."""
    input:
        btf=result("btf"),
    output:
        height=result("register_height"),
        btf=result("register_btf"),
    params:
        # every knob of the estimate: changing one re-registers and re-fits
        options=lambda wc: plain({k: v for k, v in config["register"].items() if k != "enabled"}),
    log:
        log_of("register/{state}"),
    benchmark:
        benchmark_of("register/{state}")
    threads: threads_for("other")
    resources:
        mem_mb=4000,
        runtime=30,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/register.py"
