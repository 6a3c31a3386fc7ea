"""What the benchmark drivers share: one core per process, the data sets, the sweep config.

Importing this module first (before numpy and numba: a driver run as a script imports it before
them) pins numba, OpenMP, OpenBLAS and MKL to one thread, so every time is per core and BLAS
results do not depend on the machine's core count; when numba is already loaded (a test imported
pilefit first) the environment is left alone.

* :func:`make_synthetic` -- a one-state synthetic dataset (:func:`pilefit.btf.synthesize_dataset`)
  and its ground truth, cached;
* :func:`load_real_fits` -- a crop of the real Alcantara fits (``../shared/data/alcantara-fits``);
* :func:`make_rendered` -- params rendered with eq. 5 (+ effects) into a lossless DFMF file, cached;
* :func:`load_config` -- ``benchmarks/sweep.yaml`` (with its ``quick:`` section on request).
"""

from __future__ import annotations

import os
import sys

if "numba" not in sys.modules:  # run as a script: one core per point (imported by a test: leave it)
    for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

import copy  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import yaml  # noqa: E402

from pilefit.btf import dome1_directions, render_btf_values, synthesize_dataset, write_btf  # noqa: E402
from pilefit.textures import read_texture  # noqa: E402

__all__ = ["ROOT", "SHARED_FITS", "make_synthetic", "load_real_fits", "make_rendered", "load_config"]

ROOT = Path(__file__).resolve().parents[1]
#: Real fits lent to the project (never committed), beside the checkout.
SHARED_FITS = ROOT.parent / "shared" / "data" / "alcantara-fits"


def make_synthetic(out_dir, size, seed, state, effects):
    """A one-state synthetic dataset (cached): ``(btf path, truth params dict)``."""
    out_dir = Path(out_dir)
    if not (out_dir / "dataset.json").exists():
        synthesize_dataset(out_dir, size, size, states=[state], seed=seed, effects=effects)
    truth = read_texture(out_dir / "truth" / f"{state}.exr")
    return out_dir / f"{state}.btf", {k: truth[k] for k in ("kd", "ks", "basis", "sigma")}


def load_real_fits(name, size, offset):
    """A ``size x size`` crop of a real Alcantara fit as a params dict (float64)."""
    path = SHARED_FITS / f"{name}.npz"
    if not path.exists():
        raise FileNotFoundError(f"{path}: real fits absent")
    z = np.load(path)
    r, c = offset
    sl = (slice(r, r + size), slice(c, c + size))
    p = {"kd": z["kd"][sl], "ks": z["ks"][sl], "basis": z["quat_xyzw"][sl], "sigma": z["sigma_xy"][sl]}
    return {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in p.items()}


def make_rendered(out_dir, params, effects, seed, directions=None):
    """Render ``params`` with eq. 5 (+ effects) into a lossless DFMF file (cached)."""
    out_dir = Path(out_dir)
    path = out_dir / "rendered.btf"
    if not path.exists():
        out_dir.mkdir(parents=True, exist_ok=True)
        dirs = dome1_directions() if directions is None else np.asarray(directions, dtype=np.float64)
        vals, _ = render_btf_values(params, dirs, dirs, effects, seed=seed)
        write_btf(path, vals, dirs, dirs, n_components=effects.get("compression"), seed=seed)
    return path


def load_config(path, quick):
    """The sweep config (a mapping with an ``axes`` section); ``quick``: its ``quick:`` keys override.

    Raises ``ValueError`` naming the file when it cannot be read or has no ``axes``.
    """
    path = Path(path)
    try:
        cfg = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"{path}: cannot read the sweep config ({exc})") from None
    if not isinstance(cfg, dict) or "axes" not in cfg:
        raise ValueError(f"{path}: expected a mapping with an 'axes' section")
    if quick:
        q = cfg.get("quick", {})
        cfg = copy.deepcopy(cfg)
        for k, v in q.items():
            cfg[k] = v
    cfg["_path"] = str(path)
    return cfg
