# Helpers shared by every stage: config validation, datasets, states, the tile grid
# (computed at parse time), fitting options per stage, and the target lists.
import math
import re
from pathlib import Path

import numpy as np
from snakemake.exceptions import WorkflowError
from snakemake.utils import validate

from pilefit import tiles as pilefit_tiles
from pilefit.states import STATES, brushing_direction

# Keys the user actually wrote under `fit:` (before the schema fills in the library defaults):
# only these override the preset.
FIT_OVERRIDE_KEYS = sorted((config.get("fit") or {}).keys()) if isinstance(config.get("fit"), dict) else []



def check_config(conf, schema_path):
    """Validate ``conf`` against the schema; a WorkflowError listing every bad key, one per line."""
    import jsonschema
    import yaml

    with open(schema_path) as f:
        schema = yaml.safe_load(f)
    validator = jsonschema.Draft202012Validator(schema)
    problems = []
    for err in sorted(validator.iter_errors(conf), key=lambda e: list(map(str, e.absolute_path))):
        key = ".".join(str(p) for p in err.absolute_path) or "(top level)"
        problems.append(f"  {key}: {err.message}")
    if problems:
        raise WorkflowError("invalid config (schema workflow/schemas/config.schema.yaml):\n" + "\n".join(problems))


SCHEMA = workflow.source_path("../schemas/config.schema.yaml")
check_config(config, SCHEMA)
validate(config, SCHEMA)  # fills in the defaults


wildcard_constraints:
    dataset=r"[A-Za-z0-9_.-]+",
    state="|".join(STATES),
    tile=r"x\d+y\d+w\d+h\d+",
    region=r"x\d+y\d+w\d+h\d+",


# ---------------------------------------------------------------------------------------------
# states and datasets

STATES_RUN = [s for s in STATES if s in config["states"]]  # authors' order whatever the config's


def dataset_kind(dataset):
    """'synthetic' or 'btf'."""
    return "synthetic" if "synthetic" in config["datasets"][dataset] else "btf"


def dataset_states(dataset):
    """States fitted for ``dataset``: the configured states (a btf dataset must provide them all)."""
    return STATES_RUN


def state_direction(dataset, state):
    """Brushing direction (x, y) of ``state``: the config's for imported files, else the name's."""
    entry = config["datasets"][dataset].get("btf", {}).get(state, {})
    d = entry.get("direction")
    return [float(v) for v in (d if d is not None else brushing_direction(state))]


def _check_btf_datasets():
    """Parse-time checks of imported datasets: files exist, states covered, same directions.

    Raises a WorkflowError naming the key or the file, so a bad config stops before any job.
    """
    headers = {}
    for name, ds in config["datasets"].items():
        if "btf" not in ds:
            continue
        missing = [s for s in STATES_RUN if s not in ds["btf"]]
        if missing:
            raise WorkflowError(
                f"invalid config: datasets.{name}.btf has no file for the state(s) {', '.join(missing)}"
            )
        from pilefit.btf import read_btf

        ref = None
        for state in STATES_RUN:
            path = Path(ds["btf"][state]["path"])
            key = f"datasets.{name}.btf.{state}.path"
            if not path.is_file():
                raise WorkflowError(f"invalid config: {key}: no such file {path}")
            try:
                btf = read_btf(path)
            except ValueError as exc:
                raise WorkflowError(f"invalid config: {key}: {exc}") from None
            lights, views = np.asarray(btf.lights), np.asarray(btf.views)
            if ref is None:
                ref = (state, path, btf.width, btf.height, lights, views)
            else:
                rstate, rpath, rw, rh, rl, rv = ref
                if (btf.width, btf.height) != (rw, rh):
                    raise WorkflowError(
                        f"invalid config: {path} ({state}) is {btf.width}x{btf.height} texels, "
                        f"{rpath} ({rstate}) is {rw}x{rh}"
                    )
                if lights.shape != rl.shape or views.shape != rv.shape or not (
                    np.allclose(lights, rl, atol=1e-6) and np.allclose(views, rv, atol=1e-6)
                ):
                    raise WorkflowError(
                        f"invalid config: {path} ({state}) has other light/view directions than "
                        f"{rpath} ({rstate}); all states of a dataset must share one sampling"
                    )
        headers[name] = (ref[2], ref[3], len(ref[4]), len(ref[5]))
    return headers


BTF_SIZES = _check_btf_datasets()


def dataset_size(dataset):
    """(width, height) in texels: from the config for the synthetic dataset, else the header."""
    ds = config["datasets"][dataset]
    if "synthetic" in ds:
        return ds["synthetic"]["width"], ds["synthetic"]["height"]
    return BTF_SIZES[dataset][:2]


def dataset_directions(dataset):
    """(lights, views) of ``dataset``: the 151 Dome 1 directions each for the synthetic one."""
    if dataset_kind(dataset) == "synthetic":
        from pilefit.btf.directions import dome1_directions

        n = len(dome1_directions())
        return n, n
    return BTF_SIZES[dataset][2:]


# ---------------------------------------------------------------------------------------------
# the tile grid

def parse_tile(name):
    """(x0, y0, w, h) of a tile or region name such as ``x0016y0000w16h16``."""
    try:
        return pilefit_tiles.parse_tile(name)
    except ValueError as exc:
        raise WorkflowError(str(exc)) from None


_TILE_GRIDS = {}


def tile_grid(dataset):
    """{tile name: (x0, y0, w, h)} covering ``dataset`` row by row (pilefit.tiles.tile_grid)."""
    if dataset not in _TILE_GRIDS:
        width, height = dataset_size(dataset)
        grid = pilefit_tiles.tile_grid(width, height, config["tile_size"])
        _TILE_GRIDS[dataset] = {pilefit_tiles.tile_name(t): tuple(t) for t in grid}
    return _TILE_GRIDS[dataset]


def tiles(dataset):
    """Tile names covering ``dataset`` row by row."""
    return list(tile_grid(dataset))


def tile_box(wc):
    """(x0, y0, w, h) of the job's tile, from the grid; an error for a name not in the grid."""
    try:
        return tile_grid(wc.dataset)[wc.tile]
    except KeyError:
        raise WorkflowError(
            f"tile {wc.tile} is not in the grid of dataset {wc.dataset} (tile_size {config['tile_size']})"
        ) from None


def tile_boxes(dataset, names):
    """The (x0, y0, w, h) of the tiles ``names``, in order (the merge's and region's params)."""
    grid = tile_grid(dataset)
    return [grid[t] for t in names]


def tiles_overlapping(dataset, region):
    """Tiles that share a texel with a region name; an error if the region leaves the image."""
    x0, y0, w, h = parse_tile(region)
    width, height = dataset_size(dataset)
    if x0 + w > width or y0 + h > height:
        raise WorkflowError(f"region {region} is outside the {width}x{height} texels of dataset {dataset}")
    grid = list(tile_grid(dataset).values())
    return [pilefit_tiles.tile_name(t) for t in pilefit_tiles.overlapping(grid, (x0, y0, w, h))]


# ---------------------------------------------------------------------------------------------
# fitting options: preset + the user's overrides, split by the stage that reads them, so that a
# changed knob changes the params (and re-runs the jobs) of that stage and the stages after it only


def fit_options():
    from pilefit.fit import options as fit_opts

    overrides = {k: config["fit"][k] for k in FIT_OVERRIDE_KEYS}
    try:
        return fit_opts.resolve_options(config["preset"], overrides)
    except ValueError as exc:
        raise WorkflowError(f"invalid config: fit: {exc}") from None


# Which knobs each stage reads: the NDF maps (eq. 7-8, pilefit/fit/ndf.py: estimate_ndf) read
# their resolution, samples and the seed; the per-tile fit (NDF, initial guess, least squares)
# reads every knob. Knobs that change only speed or memory are left out, so changing them
# re-runs nothing.
NDF_KNOBS = ("ndf_resolution", "ndf_samples", "seed")
PERFORMANCE_KNOBS = ("threads", "chunk_texels")


def stage_options(stage):
    """Resolved options that the stage 'ndf' (the NDF maps diagnostic) or 'fit' reads.

    A sorted plain dict; these are the stage's ``params``, so Snakemake re-runs its jobs
    (and the jobs after them) when one of them changes, and only then.
    """
    opts = fit_options()
    keys = NDF_KNOBS if stage == "ndf" else set(opts) - set(PERFORMANCE_KNOBS)
    return {k: plain(opts[k]) for k in sorted(keys)}


# ---------------------------------------------------------------------------------------------
# resources of the per-tile jobs, from what the job holds (pilefit.fit.tile.fit_memory: the NDF
# maps, one chunk of pairs, a decoded block, the interpreter), with a margin; measured in
# docs/scaling.md. Cluster executors ask for these; the local run uses them to limit parallel jobs
# only when --resources mem_mb=... is given.
MEM_MARGIN = 1.25


def tile_mem_mb(wildcards, attempt=1):
    """MB for a tile job: fit_memory of its texels, pairs, map size and the BTF's directions, x1.25."""
    from pilefit.fit.tile import fit_memory

    _, _, w, h = tile_box(wildcards)
    n_lights, n_views = dataset_directions(wildcards.dataset)
    est = fit_memory(fit_options(), w, h, n_lights, n_views, tile=max(w, h))
    return int(math.ceil(est / 1e6 * MEM_MARGIN * attempt / 100.0)) * 100


def tile_runtime_min(wildcards, attempt=1):
    """Minutes: 4 ms per texel and 1000 pairs on one thread (docs/scaling.md), x3, at least 10."""
    _, _, w, h = tile_box(wildcards)
    opts = fit_options()
    n_lights, n_views = dataset_directions(wildcards.dataset)
    pairs = min(opts["n_pairs"] or n_lights * n_views, n_lights * n_views)
    return max(10, int(math.ceil(3 * attempt * w * h * 4e-3 * pairs / 1000 / 60)))


def plain(v):
    """Plain values with dicts sorted by key: Snakemake compares params across runs by their
    text, so a config written in another key order must give the same params."""
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if isinstance(v, dict):
        return {k: plain(x) for k, x in sorted(v.items())}
    return v


# ---------------------------------------------------------------------------------------------
# rule helpers


def dataset_names_regex(kind):
    names = [re.escape(d) for d in config["datasets"] if dataset_kind(d) == kind]
    return "|".join(names) if names else "(?!)"  # (?!) never matches


def btf_of(wc):
    return f"results/{wc.dataset}/btf/{wc.state}.btf"


def tile_fits(wc, names):
    """The (temporary) fitted parameters of the tiles ``names`` of a state."""
    return [f"results/{wc.dataset}/tiles/{wc.state}/{t}.fit.npz" for t in names]


def report_png(kind, category, caption):
    return report(
        f"results/{{dataset}}/diagnostics/{{state}}/{kind}.png",
        caption=f"../report/{caption}.rst",
        category=category,
        subcategory="{dataset}",
        labels={"dataset": "{dataset}", "state": "{state}", "figure": kind},
    )


# ---------------------------------------------------------------------------------------------
# targets


def res(dataset, *parts):
    return str(Path("results", dataset, *parts))


def textures_targets():
    return [res(d, "svbrdf", f"{s}.exr") for d in config["datasets"] for s in dataset_states(d)]


def previews_targets():
    return [res(d, "svbrdf", f"{s}.png") for d in config["datasets"] for s in dataset_states(d)]


DIAG_PER_STATE = ["psnr", "glyphs", "tangents", "before_after", "histograms"]


def diagnostics_targets():
    out = []
    for d in config["datasets"]:
        for s in dataset_states(d):
            out += [res(d, "diagnostics", s, f"{kind}.png") for kind in DIAG_PER_STATE]
            if dataset_kind(d) == "synthetic":
                out += [res(d, "diagnostics", s, "errors.png"), res(d, "diagnostics", s, "errors.tsv")]
            if config["diagnostics"]["ndf_maps"]:
                out += [res(d, "diagnostics", s, "ndf", f"{t}.npz") for t in tiles(d)]
        out.append(res(d, "diagnostics", "summary.html"))  # the page across states (rule state_summary)
    return out


def renders_targets():
    return [res(d, "diagnostics", s, "render.png") for d in config["datasets"] for s in dataset_states(d)]


def exports_targets():
    out = []
    for d in config["datasets"]:
        for s in dataset_states(d):
            if "mitsuba" in config["export"]["formats"]:
                out += [res(d, "exports", "mitsuba", s), res(d, "exports", "mitsuba", f"{s}.png")]
            if "gltf" in config["export"]["formats"]:
                out += [res(d, "exports", "gltf", f"{s}.glb"), res(d, "exports", "gltf", f"{s}.error.png")]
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


def threads_for(kind):
    return config["threads"][kind]
