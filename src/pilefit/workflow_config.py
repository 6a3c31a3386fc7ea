"""The pipeline's configuration, checked and resolved once: the library side of the workflow.

``workflow/rules/common.smk`` calls :func:`load_config` once, when Snakemake parses the
workflow, with Snakemake's ``config`` dict. That one call

1. validates the config against the JSON schema (``workflow/schemas/config.schema.yaml``, the
   one place of the knobs' bounds), reporting every problem at once, each under its key, refuses
   every NaN or infinite number (JSON schema bounds let YAML's ``.nan`` through) and fills in
   the schema's defaults;
2. checks what the schema cannot say: the registration knobs together
   (:func:`check_register_knobs`), the synthetic effects
   (:func:`pilefit.btf.effects.resolve_effects`);
3. resolves the fitting options: the preset plus only the keys the user wrote under ``fit:``
   (:func:`pilefit.fit.options.resolve_options`, the library's own checks);
4. bounds the size of the work: at most :data:`MAX_TILE_JOBS` tile jobs (checked from the
   sizes, before any tile grid is built), and a tile job's memory estimate
   (:func:`pilefit.fit.pairs.fit_memory`) within the memory available, as ``pilefit fit`` checks;
5. checks the imported datasets: one readable ``.btf`` file per state, a different file for
   every state (paths resolved through symbolic links, hard links compared by inode), all of
   one size and one light/view sampling.

The schema and its checks are :mod:`pilefit.config_schema` (the command line checks its options
against the same schema, :func:`pilefit.config_schema.check_section`).

Everything the rules need from the config then comes from the returned
:class:`PipelineConfig`: the states to run, the options each stage reads (its Snakemake
``params``, so that a changed knob re-runs that stage and the ones after it, and only those),
the size and sampling of every dataset, the tile grid and the resources of a tile job. Every
problem is a :class:`~pilefit.config_schema.ConfigError` (a ``ValueError``) naming the key or the
file, raised before any job runs. Jobs rebuild their options with :func:`job_options` without checking them again.

This module never imports snakemake.
"""

from __future__ import annotations

import copy
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import memory
from .btf.directions import dome1_directions
from .btf.effects import resolve_effects
from .config_schema import ConfigError, check_schema, check_section, load_schema
from .fit.options import DEFAULTS, DETECT_DEFAULTS, NDF_KNOBS, SPEED_KNOBS, resolve_options
from .fit.pairs import fit_memory
from .fit.pool import needs_pool, POOL_BLOCK
from .states import STATES, brushing_direction
from .tiles import overlapping, parse_tile, tile_grid, tile_name

__all__ = ["PipelineConfig", "load_config", "job_options", "plain",
           "STAGES", "MEM_MARGIN", "MAX_TILE_JOBS"]

#: The per-tile stages whose params are fitting options: ``'fit'`` (rule fit_tile, and the
#: merge and region rules after it) reads every knob but the speed knobs; ``'ndf'`` (the opt-in
#: NDF maps diagnostic, :func:`pilefit.fit.ndf.estimate_ndf`) reads :data:`NDF_KNOBS`.
STAGES = ("fit", "ndf")

#: Factor on :func:`pilefit.fit.pairs.fit_memory` for a tile job's ``mem_mb`` (docs/scaling.md).
MEM_MARGIN = 1.25

#: Most tile jobs (states x tiles, over every dataset) a config may ask for: Snakemake's DAG
#: holds every job in memory (a 100000 x 100000 dataset in 32 x 32 tiles grew a dry run past
#: 16 GB); 100,000 jobs is a 1790 x 1790 state in 32 x 32 tiles, all eight states.
MAX_TILE_JOBS = 100_000


def plain(v):
    """``v`` as plain Python values (lists, floats, ints), dicts sorted by key.

    Snakemake compares a job's params across runs by their text, so a config written in another
    key order (or a tuple where the last run had a list) must give the same params.
    """
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if isinstance(v, dict):
        return {k: plain(x) for k, x in sorted(v.items())}
    return v


def _same_files(name, entries, states):
    """ConfigError where two states of a dataset name one file (through links, resolved)."""
    seen = {}
    for state in states:
        path = entries[state]["path"]
        try:
            st = os.stat(path)
            ident = (st.st_dev, st.st_ino)
        except OSError:
            ident = os.path.realpath(path)
        if ident in seen:
            other = seen[ident]
            raise ConfigError(f"invalid config: datasets.{name}.btf.{state}.path and datasets.{name}.btf.{other}.path "
                              f"are the same file ({entries[state]['path']}, {entries[other]['path']}): each state "
                              "needs its own measurement")
        seen[ident] = state


def _btf_sampling(name, entries, states):
    """``(width, height, n_lights, n_views)`` of an imported dataset, checked file by file.

    Every state of ``states`` must have a readable ``.btf`` file of its own (not the file of
    another state, however the path is spelt); all files must have the same size in texels and
    the same light and view directions (to 1e-6). ConfigError otherwise, naming the key or the file.
    """
    missing = [s for s in states if s not in entries]
    if missing:
        raise ConfigError(f"invalid config: datasets.{name}.btf has no file for the state(s) {', '.join(missing)}")
    for state in states:
        path = entries[state]["path"]
        if not Path(path).is_file():
            raise ConfigError(f"invalid config: datasets.{name}.btf.{state}.path: no such file {path}")
    _same_files(name, entries, states)
    # deferred: the DFMF reader loads numba, which only imported datasets need at parse time
    from .btf import read_btf

    ref = None
    for state in states:
        path = entries[state]["path"]
        key = f"datasets.{name}.btf.{state}.path"
        try:
            with read_btf(path) as btf:
                cur = (state, path, btf.width, btf.height, np.array(btf.lights), np.array(btf.views))
        except (OSError, ValueError) as exc:
            raise ConfigError(f"invalid config: {key}: {exc}") from None
        if ref is None:
            ref = cur
            continue
        (rstate, rpath, rw, rh, rl, rv), (_, _, w, h, lights, views) = ref, cur
        if (w, h) != (rw, rh):
            raise ConfigError(f"invalid config: {path} ({state}) is {w}x{h} texels, {rpath} ({rstate}) is {rw}x{rh}")
        if lights.shape != rl.shape or views.shape != rv.shape or not (
                np.allclose(lights, rl, atol=1e-6) and np.allclose(views, rv, atol=1e-6)):
            raise ConfigError(f"invalid config: {path} ({state}) has other light/view directions than {rpath} "
                              f"({rstate}); all states of a dataset must share one sampling")
    return ref[2], ref[3], len(ref[4]), len(ref[5])


def _synthetic_sampling(entry):
    """``(width, height, n_lights, n_views)`` of the synthetic dataset: Dome 1's 151 x 151."""
    n = len(dome1_directions())
    return entry["width"], entry["height"], n, n


@dataclass(frozen=True)
class PipelineConfig:
    """The checked configuration and what the rules derive from it (:func:`load_config`).

    Attributes
    ----------
    config : dict   the validated config, defaults filled in (the same object Snakemake holds)
    states : tuple of str   the states to run, in the authors' order (:data:`pilefit.states.STATES`)
    options : dict   the resolved fitting options (preset + the keys written under ``fit:``)
    sampling : dict   ``{dataset: (width, height, n_lights, n_views)}``
    """

    config: dict
    states: tuple
    options: dict
    sampling: dict
    _grids: dict = field(default_factory=dict, repr=False, compare=False)

    def dataset_kind(self, dataset):
        """``'synthetic'`` or ``'btf'``."""
        return "synthetic" if "synthetic" in self.config["datasets"][dataset] else "btf"

    def dataset_size(self, dataset):
        """``(width, height)`` in texels: the config's for the synthetic dataset, else the files'."""
        return self.sampling[dataset][:2]

    def dataset_directions(self, dataset):
        """``(n_lights, n_views)`` of the dataset's BTFs."""
        return self.sampling[dataset][2:]

    def state_direction(self, dataset, state):
        """Brushing direction ``[x, y]`` of ``state``: the config's for an imported file, else the name's."""
        entry = self.config["datasets"][dataset].get("btf", {}).get(state, {})
        d = entry.get("direction")
        return [float(v) for v in (d if d is not None else brushing_direction(state))]

    def needs_pool(self):
        """Whether the tiles need the state's pooled estimates (:func:`pilefit.fit.pool.needs_pool`)."""
        return needs_pool(self.options)

    def pool_box(self, texels=False):
        """The block the pooled-estimates job holds at once (one :data:`pilefit.fit.pool.POOL_BLOCK`
        block); ``texels=True``: a box with the subsample's texels, for its run time."""
        if texels:
            return (0, 0, int(self.options["term_pool_texels"]), 1)
        return (0, 0, POOL_BLOCK, POOL_BLOCK)

    def stage_options(self, stage):
        """The resolved options that ``stage`` (one of :data:`STAGES`) reads, plain and sorted.

        These are the stage's Snakemake ``params``: changing one of them re-runs the stage's
        jobs (and those after them); the speed knobs (:data:`pilefit.fit.options.SPEED_KNOBS`)
        are in no stage, so changing them re-runs nothing.
        """
        if stage == "fit":
            keys = set(self.options) - set(SPEED_KNOBS)
        elif stage == "ndf":
            keys = NDF_KNOBS
        else:
            raise ValueError(f"unknown stage {stage!r}; expected one of {STAGES}")
        return {k: plain(self.options[k]) for k in sorted(keys)}

    # ----------------------------------------------------------------------------- the tile grid

    def tile_grid(self, dataset):
        """``{tile name: (x0, y0, w, h)}`` covering ``dataset`` row by row (:func:`pilefit.tiles.tile_grid`)."""
        if dataset not in self._grids:
            width, height = self.dataset_size(dataset)
            grid = tile_grid(width, height, self.config["tile_size"])
            self._grids[dataset] = {tile_name(t): tuple(t) for t in grid}
        return self._grids[dataset]

    def tile_box(self, dataset, tile):
        """``(x0, y0, w, h)`` of the tile named ``tile``; ValueError for a name not in the grid."""
        try:
            return self.tile_grid(dataset)[tile]
        except KeyError:
            raise ValueError(f"tile {tile} is not in the grid of dataset {dataset} "
                             f"(tile_size {self.config['tile_size']})") from None

    def tiles_overlapping(self, dataset, region):
        """Names of the tiles sharing a texel with the region name ``region``, in grid order.

        ValueError for a malformed name or a region that leaves the image.
        """
        x0, y0, w, h = parse_tile(region)
        width, height = self.dataset_size(dataset)
        if x0 + w > width or y0 + h > height:
            raise ValueError(f"region {region} is outside the {width}x{height} texels of dataset {dataset}")
        grid = list(self.tile_grid(dataset).values())
        return [tile_name(t) for t in overlapping(grid, (x0, y0, w, h))]

    # ------------------------------------------------------------------ resources of a tile job

    def tile_mem_mb(self, dataset, box, attempt=1):
        """MB a tile job asks for: :func:`pilefit.fit.pairs.fit_memory` x :data:`MEM_MARGIN` x attempt.

        ``box`` is the tile ``(x0, y0, w, h)``; rounded up to 100 MB. The estimate covers the NDF
        maps, one chunk of pairs, a decoded block and the interpreter (docs/scaling.md).
        """
        _, _, w, h = box
        n_lights, n_views = self.dataset_directions(dataset)
        est = fit_memory(self.options, w, h, n_lights, n_views, tile=max(w, h))
        return int(math.ceil(est / 1e6 * MEM_MARGIN * attempt / 100.0)) * 100

    def tile_runtime_min(self, dataset, box, attempt=1):
        """Minutes for a tile job: 4 ms per texel and 1000 pairs on one thread (docs/scaling.md),
        x3 x attempt, at least 10."""
        _, _, w, h = box
        n_lights, n_views = self.dataset_directions(dataset)
        pairs = min(self.options["n_pairs"] or n_lights * n_views, n_lights * n_views)
        return max(10, int(math.ceil(3 * attempt * w * h * 4e-3 * pairs / 1000 / 60)))

    def register_mem_mb(self, dataset, attempt=1):
        """MB a register job asks for: :func:`pilefit.parallax.estimate_memory` of the dataset's
        size with the config's candidate heights, plus a 64-texel subsample fit's
        (:meth:`tile_mem_mb` of an 8 x 8 block, which holds the interpreter), x attempt; at least
        the 4000 MB the rule asked for before."""
        # deferred: the parallax package loads its compiled kernels, which only the register stage needs
        from .parallax import estimate_memory

        w, h = self.dataset_size(dataset)
        _, n_views = self.dataset_directions(dataset)
        r = self.config["register"]
        est = estimate_memory(w, h, n_views, (r["z_min"], r["z_max"]), r["z_step"]) * MEM_MARGIN / 1e6
        return max(4000, int(math.ceil((est + self.tile_mem_mb(dataset, (0, 0, 8, 8))) * attempt / 100.0)) * 100)

    def synth_mem_mb(self, dataset, attempt=1):
        """MB a synthesis job (one state of the synthetic dataset) asks for.

        :func:`pilefit.btf.synth.synth_memory` of the dataset's size and effects (its formula is
        measured in tests/test_btf_stream.py) x 1.25 x attempt.
        """
        # deferred: the synthesis imports scipy.ndimage, which only synthetic datasets need
        from .btf.synth import synth_memory
        syn = plain(self.config["datasets"][dataset]["synthetic"])
        eff = resolve_effects(syn.get("effects"))
        d = dome1_directions()
        need, _ = synth_memory(syn["width"], syn["height"], len(d), len(d), eff["compression"],
                               views=d, parallax=eff["parallax"], height_field=bool(eff.get("height_field")))
        return int(need * 1.25 * attempt / 1e6) + 1


def load_config(conf, schema_path):
    """Check ``conf`` once and derive what the rules need (module docstring, steps 1-5).

    Parameters
    ----------
    conf : dict   Snakemake's ``config``; the schema's defaults are filled in, in place
    schema_path : str or path   the JSON schema (YAML)

    Returns
    -------
    PipelineConfig

    Raises
    ------
    ConfigError
        Every schema problem at once (NaN and infinities among them); else the first bad
        registration knob, effect, fitting option, work size or imported file.
    """
    # only the keys written under `fit:` override the preset (over the detection defaults,
    # DETECT_DEFAULTS), not the schema's defaults
    written = sorted(conf["fit"]) if isinstance(conf.get("fit"), dict) else []
    check_schema(conf, load_schema(schema_path), name=str(schema_path))
    _check_register(conf["register"])
    for name, ds in conf["datasets"].items():
        if "synthetic" in ds:
            _check_effects(name, ds["synthetic"])
    try:
        options = resolve_options(conf["preset"], {**DETECT_DEFAULTS, **{k: conf["fit"][k] for k in written}})
    except ValueError as exc:
        raise ConfigError(f"invalid config: fit: {exc}") from None
    states = tuple(s for s in STATES if s in conf["states"])
    sampling = {name: _synthetic_sampling(ds["synthetic"]) if "synthetic" in ds else _btf_sampling(name, ds["btf"], states)
                for name, ds in conf["datasets"].items()}
    _check_tile_jobs(conf, states, sampling)
    pipeline = PipelineConfig(conf, states, options, sampling)
    for name in conf["datasets"]:
        _check_tile_memory(pipeline, name)
    return pipeline


#: Most candidate heights of the registration's plane sweep, ``(z_max - z_min) / z_step``
#: (:func:`pilefit.parallax.estimate_height`).
MAX_CANDIDATES = 10000


def check_register_knobs(knobs, prefix="register"):
    """The estimate's knobs, checked as the config's ``register`` section is: the one validation.

    The config schema's types and bounds (:func:`check_section`, finite
    numbers only), then what the schema cannot say: ``z_max > z_min`` and at most
    :data:`MAX_CANDIDATES` candidate heights.

    Parameters
    ----------
    knobs : dict   ``max_tan``, ``z_min``, ``z_max``, ``z_step``, ``window``, ``min_confidence``,
        ``min_gain``, ``view_search``, ``smoothness`` (missing ones take the schema's defaults)
    prefix : str   how the messages name the section (``'register'``; ``''``: the bare knob)

    Returns
    -------
    dict   the knobs, defaults filled in.

    Raises
    ------
    ValueError (:class:`ConfigError`) naming the knob.
    """
    k = check_section(knobs, ("properties", "register"), prefix)
    k.pop("enabled", None)
    name = (lambda key: f"{prefix}.{key}") if prefix else (lambda key: key)
    if not k["z_max"] > k["z_min"]:
        raise ConfigError(f"{name('z_max')} ({k['z_max']}) must be above {name('z_min')} ({k['z_min']})")
    n = (k["z_max"] - k["z_min"]) / k["z_step"]
    if n > MAX_CANDIDATES:
        raise ConfigError(f"{name('z_step')} {k['z_step']} gives {n:.3g} candidate heights from {k['z_min']} to "
                          f"{k['z_max']}, more than {MAX_CANDIDATES}: raise z_step or narrow z_min .. z_max")
    return k


def _check_register(section):
    """The registration knobs together (:func:`check_register_knobs`); ConfigError naming them."""
    knobs = {k: v for k, v in section.items() if k != "enabled"}
    try:
        check_register_knobs(knobs, prefix="register")
    except ValueError as exc:
        raise ConfigError(f"invalid config: {exc}") from None


def _check_effects(name, synthetic):
    """The synthetic effects as the synthesis checks them (:func:`pilefit.btf.effects.resolve_effects`)."""
    try:
        resolve_effects(plain(synthetic.get("effects")))
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"invalid config: datasets.{name}.synthetic.effects: {exc}") from None


def _check_tile_jobs(conf, states, sampling):
    """ConfigError when the tile grids would hold more than :data:`MAX_TILE_JOBS` jobs.

    Counted from the sizes (``sampling``: :attr:`PipelineConfig.sampling`), before any grid is built.
    """
    ts = conf["tile_size"]
    total, sizes = 0, []
    for name, (w, h, _, _) in sampling.items():
        n = math.ceil(w / ts) * math.ceil(h / ts) * len(states)
        total += n
        sizes.append(f"{name}: {w} x {h} texels, {n} jobs")
    if total > MAX_TILE_JOBS:
        raise ConfigError(f"invalid config: {total} tile jobs ({len(states)} states in {ts} x {ts} tiles; "
                          f"{'; '.join(sizes)}), more than the {MAX_TILE_JOBS} a workflow may hold: "
                          "raise tile_size or fit a smaller dataset")


def _check_tile_memory(pipeline, name):
    """ConfigError when a tile job of ``name`` would need more memory than is available.

    The check ``pilefit fit`` runs (:func:`pilefit.commands._guards.check_fit_memory`): the
    largest tile's :func:`pilefit.fit.pairs.fit_memory` against the memory available here.
    """
    width, height = pipeline.dataset_size(name)
    ts = pipeline.config["tile_size"]
    w, h = min(ts, width), min(ts, height)
    n_lights, n_views = pipeline.dataset_directions(name)
    need, avail = fit_memory(pipeline.options, w, h, n_lights, n_views, tile=max(w, h)), memory.available_memory()
    if need > avail:
        knobs = ", ".join(f"fit.{k}={pipeline.options[k]}" for k in ("ndf_resolution", "ndf_samples", "n_pairs"))
        raise ConfigError(f"invalid config: a tile job of dataset {name} ({knobs}, tile_size {ts}) needs "
                          f"~{memory.format_bytes(need)} of memory, more than the "
                          f"{memory.format_bytes(avail)} available")


def job_options(stage_options, threads):
    """The options dict a job of a stage runs with, from its params (no second validation).

    Parameters
    ----------
    stage_options : dict   :meth:`PipelineConfig.stage_options` (checked when the workflow was parsed)
    threads : int   the job's threads (Snakemake's ``threads``)

    Returns
    -------
    dict with the keys of :data:`pilefit.fit.options.DEFAULTS`: the library defaults (the speed
    knobs among them), the stage's knobs with the defaults' types (tuples where they are
    tuples) and ``threads``.
    """
    opts = copy.deepcopy(DEFAULTS)
    for key, value in stage_options.items():
        if key not in DEFAULTS:
            raise ValueError(f"job options: unknown option {key!r}")
        opts[key] = tuple(value) if isinstance(DEFAULTS[key], tuple) else value
    opts["threads"] = int(threads)
    return opts
