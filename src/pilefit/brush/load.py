"""The eight state textures on disk: finding them in a results folder, reading and checking them."""

from __future__ import annotations

from pathlib import Path

from pilefit.params import check_params
from pilefit.states import STATES
from pilefit.textures import read_texture

from .blend import PARAM_KEYS

__all__ = ["find_state_textures", "load_states", "load_some_states"]


def _complete(d):
    """The eight ``<state>.exr`` of folder ``d`` (directly or in ``svbrdf/``), or None."""
    for cand in (d, d / "svbrdf"):
        files = [cand / f"{s}.exr" for s in STATES]
        if all(f.is_file() for f in files):
            return files
    return None


def find_state_textures(folder, dataset=None):
    """The eight state textures under a folder, in :data:`~pilefit.states.STATES` order.

    ``folder`` may hold ``<state>.exr`` itself, an ``svbrdf/`` folder, or be the ``results/``
    folder of the pipeline (``results/<dataset>/svbrdf/<state>.exr``): with one complete
    dataset there it is used, with several ``dataset`` must name one.

    Raises ValueError naming the folder, what is missing and which datasets exist.
    """
    d = Path(folder)
    if not d.is_dir():
        raise ValueError(f"{d}: no such results directory")
    if dataset is not None:
        files = _complete(d / dataset)
        if files is None:
            have = sorted(p.name for p in d.iterdir() if p.is_dir() and _complete(p))
            raise ValueError(f"{d}: dataset {dataset!r} has no complete set of state textures "
                             f"(complete: {', '.join(have) or 'none'})")
        return files
    files = _complete(d)
    if files is not None:
        return files
    datasets = sorted(p.name for p in d.iterdir() if p.is_dir() and _complete(p))
    if len(datasets) == 1:
        return _complete(d / datasets[0])
    if len(datasets) > 1:
        raise ValueError(f"{d}: several datasets ({', '.join(datasets)}); pick one with --dataset")
    missing = [s for s in STATES if not (d / f"{s}.exr").is_file() and not (d / "svbrdf" / f"{s}.exr").is_file()]
    raise ValueError(f"{d}: no complete set of state textures (<state>.exr here, in svbrdf/ or in "
                     f"<dataset>/svbrdf/); missing {', '.join(missing)}")


def _state_files(sources, dataset=None):
    sources = [Path(s) for s in sources]
    if len(sources) == 1 and sources[0].is_dir():
        return find_state_textures(sources[0], dataset)
    if len(sources) == 1 and not sources[0].exists():
        raise ValueError(f"{sources[0]}: no such results directory or texture")
    missing = [str(s) for s in sources if not s.is_file()] if len(sources) == len(STATES) else []
    if missing:
        raise ValueError(f"state textures missing: {', '.join(missing)}")
    if len(sources) != len(STATES):
        raise ValueError(f"expected {len(STATES)} state textures in the order {', '.join(STATES)} "
                         f"or one results directory, got {len(sources)} paths")
    return sources


def load_states(sources, dataset=None):
    """Read and validate the eight state textures.

    ``sources`` is either a single directory (see :func:`find_state_textures`: ``<state>.exr``
    directly, under ``svbrdf/``, or the pipeline's ``results/`` folder with ``dataset``) or
    eight ``.exr`` paths in :data:`~pilefit.states.STATES` order. Every texture is checked
    with :func:`pilefit.params.check_params` (NaN, negative albedo, non-unit quaternion, ...)
    and must have the size of the others. Returns ``(params_list, paths)``.
    """
    paths = _state_files(sources, dataset)
    states = [read_texture(p, require=PARAM_KEYS) for p in paths]
    for p, s in zip(paths, states):
        check_params(s, where=str(p), require=PARAM_KEYS)
    shapes = {s["kd"].shape[:2] for s in states}
    if len(shapes) != 1:
        raise ValueError(f"state textures have different sizes: "
                         + ", ".join(f"{p.name} {s['kd'].shape[:2]}" for p, s in zip(paths, states)))
    return states, paths


def _some(d):
    """``{state: path}`` of the ``<state>.exr`` in folder ``d`` (directly or in ``svbrdf/``), or None."""
    for cand in (d, d / "svbrdf"):
        files = {s: cand / f"{s}.exr" for s in STATES if (cand / f"{s}.exr").is_file()}
        if files:
            return files
    return None


def load_some_states(sources, dataset=None):
    """Like :func:`load_states`, but a folder (or the list of files) may hold only some of the states.

    ``sources``: a folder as for :func:`find_state_textures` holding one to eight ``<state>.exr``
    (a pipeline ``results/`` folder: the one dataset that has any, or ``dataset``), or ``.exr``
    paths named ``<state>.exr``, or the eight textures in state order. Returns ``(states, paths)``,
    each a list of eight in :data:`~pilefit.states.STATES` order with None for a state not there.
    ValueError naming the folder when it holds none of them.
    """
    try:
        states, paths = load_states(sources, dataset)
        return list(states), list(paths)
    except ValueError as exc:
        first = exc
    srcs = [Path(x) for x in sources]
    if len(srcs) == 1 and srcs[0].is_dir():
        d = srcs[0]
        if dataset is not None:
            files = _some(d / dataset)
        else:
            files = _some(d)
            if files is None:
                found = {p.name: f for p in sorted(d.iterdir()) if p.is_dir() and (f := _some(p))}
                if len(found) > 1:
                    raise ValueError(f"{d}: several datasets ({', '.join(found)}); pick one with --dataset")
                files = next(iter(found.values()), None)
        if files is None:
            raise first
    elif srcs and all(p.is_file() and p.suffix == ".exr" and p.stem in STATES for p in srcs):
        files = {p.stem: p for p in srcs}
        if len(files) != len(srcs):
            raise ValueError(f"a state given twice: {', '.join(map(str, srcs))}")
    else:
        raise first
    paths = [files.get(s) for s in STATES]
    states = [None if p is None else read_texture(p, require=PARAM_KEYS) for p in paths]
    for p, st in zip(paths, states):
        if st is not None:
            check_params(st, where=str(p), require=PARAM_KEYS)
    shapes = {st["kd"].shape[:2] for st in states if st is not None}
    if len(shapes) != 1:
        raise ValueError("state textures have different sizes: "
                         + ", ".join(f"{p.name} {st['kd'].shape[:2]}" for p, st in zip(paths, states) if st is not None))
    return states, paths
