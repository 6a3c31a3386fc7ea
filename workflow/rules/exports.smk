# Stage 6 (optional, `outputs: [..., exports]`): the fitted textures in other renderers.
# Mitsuba 3 exactly (the pilefit_sggx plugin), glTF 2.0 approximately (a standard material
# fitted per texel). Off by default: it adds minutes to `make run` (measured in the README).


rule export_mitsuba:
    """A ready Mitsuba 3 scene folder per state, and its sphere render beside pilefit's."""
    input:
        result("texture"),
    output:
        scene=directory(result("mitsuba")),
        figure=report(
            result("mitsuba_render"),
            caption="../report/exports_mitsuba.rst",
            category="Exports",
            subcategory="{dataset}",
            labels=state_labels("Mitsuba 3"),
        ),
    params:
        size=lambda wc: config["export"]["mitsuba_size"],
        spp=lambda wc: config["export"]["mitsuba_spp"],
    log:
        log_of("export_mitsuba/{state}"),
    benchmark:
        benchmark_of("export_mitsuba/{state}")
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/export_mitsuba.py"


rule export_gltf:
    """glTF 2.0 (metal-rough + anisotropy + sheen + normal map) fitted per texel, with its error map."""
    input:
        result("texture"),
    output:
        gltf=result("gltf"),
        figure=report(
            result("gltf_error"),
            caption="../report/exports_gltf.rst",
            category="Exports",
            subcategory="{dataset}",
            labels=state_labels("glTF 2.0"),
        ),
        params=result("gltf_params"),
    log:
        log_of("export_gltf/{state}"),
    benchmark:
        benchmark_of("export_gltf/{state}")
    threads: 1
    resources:
        mem_mb=2000,
        runtime=20,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/export_gltf.py"


rule compare_renderers:
    """One scene, every installed renderer: synthetic anisotropic textures and a crop of the first state."""
    input:
        lambda wc: result("texture", dataset=wc.dataset, state=dataset_states(wc.dataset)[0]),
    output:
        synthetic=report(
            result("renderers_synthetic"),
            caption="../report/exports_renderers.rst",
            category="Exports",
            subcategory="{dataset}",
            labels={"dataset": "{dataset}", "state": "synthetic", "figure": "renderers"},
        ),
        real=report(
            result("renderers_real"),
            caption="../report/exports_renderers.rst",
            category="Exports",
            subcategory="{dataset}",
            labels={"dataset": "{dataset}", "state": "first state, crop", "figure": "renderers"},
        ),
        json=result("renderers_json"),
    params:
        state=lambda wc: dataset_states(wc.dataset)[0],
        js_dir=f"{workflow.basedir}/tests/js",  # the npm tools of three.js (make jsdeps)
    log:
        log_of("compare_renderers/{dataset}"),
    benchmark:
        benchmark_of("compare_renderers/{dataset}")
    threads: 1
    resources:
        mem_mb=3000,
        runtime=20,
    conda:
        "../envs/pilefit.yaml"
    script:
        "../../scripts/compare_renderers.py"
