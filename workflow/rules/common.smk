# Workflow glue shared by every stage. The config is checked and resolved once, by the library
# (pilefit.workflow_config.load_config: schema and defaults, fitting options, imported BTF
# files); here are the wildcard constraints, the one table of result paths, the input and
# resource functions of the rules and the target lists.
import re

from snakemake.exceptions import WorkflowError

from pilefit import tiles as pilefit_tiles
from pilefit.states import STATES
from pilefit.config_schema import ConfigError
from pilefit.workflow_config import load_config, plain

try:
    PIPELINE = load_config(config, workflow.source_path("../schemas/config.schema.yaml"))
except ConfigError as exc:
    raise WorkflowError(str(exc)) from None


wildcard_constraints:
    dataset=r"[A-Za-z0-9_.-]+",
    state="|".join(STATES),
    tile=r"x\d+y\d+w\d+h\d+",
    region=r"x\d+y\d+w\d+h\d+",


# ---------------------------------------------------------------------------------------------
# result paths: every file of the tree, in one table; rules take their output patterns from it,
# input functions and target lists fill in its wildcards (result())

RESULTS = "results"

PATHS = {
    # stage 1, data.smk
    "btf": "{dataset}/btf/{state}.btf",
    "truth": "{dataset}/btf/truth/{state}.exr",
    # opt-in parallax registration, register.smk
    "register_height": "{dataset}/register/{state}.exr",
    # stage 2, fit.smk
    "pool": "{dataset}/pool/{state}.json",
    "tile_fit": "{dataset}/tiles/{state}/{tile}.fit.npz",
    "ndf_maps": "{dataset}/diagnostics/{state}/ndf/{tile}.npz",
    # stage 3, merge.smk
    "fit": "{dataset}/fit/{state}.npz",
    "post": "{dataset}/post/{state}.npz",
    "post_report": "{dataset}/post/{state}.json",
    "region": "{dataset}/region/{state}/{region}.exr",
    # stage 4, export.smk
    "texture": "{dataset}/svbrdf/{state}.exr",
    "preview": "{dataset}/svbrdf/{state}.png",
    # stage 5, diagnostics.smk: a figure per state, its interactive scene, the page across states
    "figure": "{dataset}/diagnostics/{state}/{figure}.png",
    "scene": "{dataset}/diagnostics/{state}/{figure}.html",
    "errors": "{dataset}/diagnostics/{state}/errors.tsv",
    "summary": "{dataset}/diagnostics/summary.html",
    "summary_table": "{dataset}/diagnostics/summary.tsv",
    # stage 6, exports.smk
    "mitsuba": "{dataset}/exports/mitsuba/{state}",
    "mitsuba_render": "{dataset}/exports/mitsuba/{state}.png",
    "gltf": "{dataset}/exports/gltf/{state}.glb",
    "gltf_error": "{dataset}/exports/gltf/{state}.error.png",
    "gltf_params": "{dataset}/exports/gltf/{state}.params.exr",
    "renderers_synthetic": "{dataset}/exports/renderers/cross_synthetic.png",
    "renderers_real": "{dataset}/exports/renderers/cross_real.png",
    "renderers_json": "{dataset}/exports/renderers/cross_renderer.json",
}

_WILDCARD = re.compile(r"{(\w+)}")


def result(name, **wildcards):
    """The path ``name`` of PATHS under results/, with ``wildcards`` filled in.

    Wildcards not given stay ``{wildcard}``: a rule's output pattern, or an input pattern that
    Snakemake fills from the job's wildcards.
    """
    pattern = f"{RESULTS}/{PATHS[name]}"
    unknown = set(wildcards) - set(_WILDCARD.findall(pattern))
    if unknown:
        raise WorkflowError(f"result path {name!r} has no wildcard(s) {', '.join(sorted(unknown))}")
    return _WILDCARD.sub(lambda m: str(wildcards.get(m.group(1), m.group(0))), pattern)


def log_of(job):
    """A rule's log file, ``job`` naming it inside the dataset's logs/ (wildcards allowed)."""
    return f"{RESULTS}/{{dataset}}/logs/{job}.log"


def benchmark_of(job):
    """A rule's benchmark table, ``job`` naming it inside the dataset's benchmarks/."""
    return f"{RESULTS}/{{dataset}}/benchmarks/{job}.tsv"


def report_png(kind, category, caption):
    """The figure ``kind`` of a state, as a report entry."""
    return report(
        result("figure", figure=kind),
        caption=f"../report/{caption}.rst",
        category=category,
        subcategory="{dataset}",
        labels=state_labels(kind),
    )


def state_labels(figure):
    """The report labels of a state's figure (a function of the job's wildcards): the state's place
    in the brushing order first, so that the report, which sorts its entries by label, lists the
    states as the summary table does."""
    return lambda wc: {"dataset": wc.dataset, "state": f"{STATES_RUN.index(wc.state) + 1}. {wc.state}",
                       "figure": figure}


# ---------------------------------------------------------------------------------------------
# datasets, states, tiles (from PIPELINE, with the library's errors as WorkflowErrors)

STATES_RUN = list(PIPELINE.states)  # authors' order whatever the config's


def _glue(fn, *args):
    try:
        return fn(*args)
    except ValueError as exc:
        raise WorkflowError(str(exc)) from None


def dataset_kind(dataset):
    """'synthetic' or 'btf'."""
    return PIPELINE.dataset_kind(dataset)


def dataset_states(dataset):
    """States fitted for ``dataset``: the configured states (a btf dataset must provide them all)."""
    return STATES_RUN


def dataset_names_regex(kind):
    names = [re.escape(d) for d in config["datasets"] if dataset_kind(d) == kind]
    return "|".join(names) if names else "(?!)"  # (?!) never matches


def tiles(dataset):
    """Tile names covering ``dataset`` row by row."""
    return list(PIPELINE.tile_grid(dataset))


def tile_box(wc):
    """(x0, y0, w, h) of the job's tile; an error for a name not in the grid."""
    return _glue(PIPELINE.tile_box, wc.dataset, wc.tile)


def tile_boxes(dataset, names):
    """The (x0, y0, w, h) of the tiles ``names``, in order (the merge's and region's params)."""
    return [_glue(PIPELINE.tile_box, dataset, t) for t in names]


def tiles_overlapping(dataset, region):
    """Tiles that share a texel with a region name; an error if the region leaves the image."""
    return _glue(PIPELINE.tiles_overlapping, dataset, region)


def parse_tile(name):
    """(x0, y0, w, h) of a tile or region name such as ``x0016y0000w16h16``."""
    return _glue(pilefit_tiles.parse_tile, name)


def tile_fits(wc, names):
    """The (temporary) fitted parameters of the tiles ``names`` of a state."""
    return [result("tile_fit", dataset=wc.dataset, state=wc.state, tile=t) for t in names]


def fitted_inputs(wildcards):
    """What the tiles are fitted to: the BTF and, with `register: {enabled: true}`, its height
    map, through which the fit reads it (the registration is never written out as a BTF)."""
    out = {"btf": result("btf")}
    if config["register"]["enabled"]:
        out["height"] = result("register_height")
    return {k: v.format(**wildcards) for k, v in out.items()}


def fit_inputs(wildcards):
    """A tile's inputs: what it is fitted to (fitted_inputs) and, with `fit: {terms: ...,
    term_scope: sample}` (the default scope) or `fit: {pair_weights: view_noise}`, the state's
    pooled estimates (rule pool_state)."""
    out = fitted_inputs(wildcards)
    if PIPELINE.needs_pool():
        out["pool"] = result("pool").format(**wildcards)
    return out


def stage_options(stage):
    """The resolved options the stage 'fit' or 'ndf' reads: the stage's params, so that Snakemake
    re-runs its jobs (and the jobs after them) when one of them changes, and only then."""
    return PIPELINE.stage_options(stage)


# resources of the per-tile jobs, from what the job holds (PipelineConfig.tile_mem_mb,
# docs/scaling.md); cluster executors ask for them, a local run uses them only with --resources


def tile_mem_mb(wildcards, attempt=1):
    return PIPELINE.tile_mem_mb(wildcards.dataset, tile_box(wildcards), attempt)


def tile_runtime_min(wildcards, attempt=1):
    return PIPELINE.tile_runtime_min(wildcards.dataset, tile_box(wildcards), attempt)


def register_mem_mb(wildcards, attempt=1):
    """The register job: the parallax estimate of the whole state plus the fit check's subsample."""
    return PIPELINE.register_mem_mb(wildcards.dataset, attempt)


def pool_mem_mb(wildcards, attempt=1):
    """The pooled-estimates job fits one 8 x 8 block at a time: a tile job's memory for it."""
    return PIPELINE.tile_mem_mb(wildcards.dataset, PIPELINE.pool_box(), attempt)


def pool_runtime_min(wildcards, attempt=1):
    return PIPELINE.tile_runtime_min(wildcards.dataset, PIPELINE.pool_box(texels=True), attempt)


def synth_mem_mb(wildcards, attempt=1):
    return PIPELINE.synth_mem_mb(wildcards.dataset, attempt)


def threads_for(kind):
    return config["threads"][kind]


# ---------------------------------------------------------------------------------------------
# targets


def _per_state(*names):
    return [result(n, dataset=d, state=s) for d in config["datasets"] for s in dataset_states(d) for n in names]


def textures_targets():
    return _per_state("texture")


def previews_targets():
    return _per_state("preview")


DIAG_PER_STATE = ["psnr", "glyphs", "tangents", "before_after", "histograms"]


def fit_has_terms():
    """The fit tries light-transport terms (`fit: {terms: ...}` other than none and auto): the textures
    carry the channels masking, multiscatter, lobe2, terms, and the diagnostics draw the terms map.
    With `auto` (the default) the state's pool decides after the workflow is parsed; the summary
    page says what it switched on."""
    return PIPELINE.options["terms"] not in ("none", "auto")


def diagnostics_targets():
    out = []
    for d in config["datasets"]:
        for s in dataset_states(d):
            out += [result("figure", dataset=d, state=s, figure=kind) for kind in DIAG_PER_STATE]
            if fit_has_terms():
                out.append(result("figure", dataset=d, state=s, figure="terms"))
            if dataset_kind(d) == "synthetic":
                out += [result("figure", dataset=d, state=s, figure="errors"), result("errors", dataset=d, state=s)]
            if config["diagnostics"]["ndf_maps"]:
                out += [result("ndf_maps", dataset=d, state=s, tile=t) for t in tiles(d)]
        out.append(result("summary", dataset=d))  # the page across states (rule state_summary)
    return out


def renders_targets():
    return [result("figure", dataset=d, state=s, figure="render") for d in config["datasets"] for s in dataset_states(d)]


def exports_targets():
    formats = config["export"]["formats"]
    out = _per_state(*(["mitsuba", "mitsuba_render"] if "mitsuba" in formats else [])
                     + (["gltf", "gltf_error"] if "gltf" in formats else []))
    if "renderers" in formats:  # once per dataset (rule compare_renderers)
        out += [result(n, dataset=d) for d in config["datasets"]
                for n in ("renderers_synthetic", "renderers_real", "renderers_json")]
    return out


OUTPUT_TARGETS = {
    "exports": exports_targets,
    "textures": textures_targets,
    "previews": previews_targets,
    "diagnostics": diagnostics_targets,
    "renders": renders_targets,
}


def all_targets():
    out = []
    for kind in config["outputs"]:
        out += OUTPUT_TARGETS[kind]()
    return out
