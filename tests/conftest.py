"""Shared fixtures."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Test files that share the session's pipeline run (:func:`full_run`): one xdist worker runs them.
WORKFLOW_RUN_FILES = ("test_workflow_run.py", "test_workflow_slurm.py")


#: The longest groups of ``make test`` (minutes on 2 cores), started first so that no worker is
#: left with one of them at the end while the other idles.
LONG_FIRST = ("workflow-run", "test_bench.py", "test_ablation.py", "test_viewer_shader.py", "test_viewer_brush.py",
              "test_cli_defects.py", "test_workflow.py", "test_viewer_objects.py", "test_config_defects.py",
              "test_register.py")


def pytest_collection_modifyitems(config, items):
    """Under ``pytest -n N --dist loadgroup`` (``make test``) each file's tests go to one worker
    together, so module fixtures are built once; the files of :data:`WORKFLOW_RUN_FILES` form
    one group (their session fixture runs once), and the groups of :data:`LONG_FIRST` come
    first. Without xdist the marks change nothing (the order only puts those files first)."""
    def group(item):
        name = item.path.name
        return "workflow-run" if name in WORKFLOW_RUN_FILES else name

    rank = {g: i for i, g in enumerate(LONG_FIRST)}
    items.sort(key=lambda item: rank.get(group(item), len(rank)))  # stable: file order otherwise
    for item in items:
        item.add_marker(pytest.mark.xdist_group(group(item)))
#: Real data lent to the project (never committed): ``../shared/data`` beside the checkout.
SHARED_DATA = ROOT.parent / "shared" / "data"


@pytest.fixture
def shared_data():
    """Path of ``../shared/data``; the test is skipped when it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real data not available at {SHARED_DATA}")
    return SHARED_DATA


@pytest.fixture
def alcantara_fits(shared_data):
    """Paths of the real Alcantara fits, by state name; skipped when absent."""
    d = shared_data / "alcantara-fits"
    files = {p.stem: p for p in sorted(d.glob("*.npz"))}
    if not files:
        pytest.skip(f"no Alcantara fits in {d}")
    return files


@pytest.fixture
def texture(tmp_path):
    """A small valid state texture (6 x 5 texels) on disk."""
    from pilefit import brush
    from pilefit.textures import write_texture

    path = tmp_path / "tex.exr"
    write_texture(path, brush.demo_states((6, 5), seed=2)[0])
    return path


@pytest.fixture
def small_btf(tmp_path):
    """A tiny valid DFMF file: 4 x 3 texels, 5 lights x 4 views (Lambertian); its ``ppmm`` is NaN."""
    import numpy as np

    from pilefit import render
    from pilefit.btf import write_btf

    lights = np.array([render.direction(t, f) for t, f in [(0, 0), (30, 20), (45, 135), (60, 250), (75, 300)]])
    views = np.array([render.direction(t, f) for t, f in [(0, 0), (23.5, 90), (52.5, 200), (67.5, 330)]])
    vals = np.broadcast_to((0.2 / np.pi * lights[:, 2])[None, None, None, :, None], (3, 4, 4, 5, 3))
    path = tmp_path / "in.btf"
    write_btf(path, np.ascontiguousarray(vals, dtype=np.float32), lights, views,
              metadata={"ppmm": float("nan")})
    return path


@pytest.fixture(scope="session")
def full_run(tmp_path_factory):
    """The tiny workflow config (``tests/data/tiny.yaml``) run to completion (tiles of 8), plus its
    report: ``(workdir, config)``. One run per test session, shared by the workflow tests (the
    run itself, re-runs, another tile size, SLURM against local)."""
    from test_workflow import SNAKEFILE, snakemake, write_config

    d = tmp_path_factory.mktemp("full")
    cfg = write_config(d / "config.yaml")
    snakemake(d, "--cores", "2", "--workflow-profile", str(SNAKEFILE.parent / "workflow/profiles/default"),
              configfile=cfg)
    snakemake(d, "--cores", "1", "--report", "results/report.html", configfile=cfg)
    return d, cfg


# --------------------------------------------------------------------------- viewer (tests/test_viewer_*.py)


@pytest.fixture(scope="session")
def browser(tmp_path_factory):
    """Headless Chromium (playwright), one per session (per xdist worker): the viewer tests' pages."""
    from viewer_support import CHROMIUM, FLAGS, TIMEOUT_MS, chromium_or_skip

    sync_api = chromium_or_skip()
    with sync_api.sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")), executable_path=CHROMIUM, args=FLAGS,
            headless=True, viewport={"width": 1300, "height": 820})
        ctx.set_default_timeout(TIMEOUT_MS)
        try:
            yield ctx
        finally:
            ctx.close()


@pytest.fixture(scope="session")
def textures(tmp_path_factory):
    """Eight demo states (48 x 64: not square, to catch transpositions) written as float32 EXR."""
    from pilefit import brush
    from pilefit.states import STATES
    from pilefit.textures import write_texture

    d = tmp_path_factory.mktemp("states")
    for s, p in zip(STATES, brush.demo_states((48, 64), seed=11)):
        write_texture(d / f"{s}.exr", p)
    return d


@pytest.fixture(scope="session")
def terms_textures(tmp_path_factory):
    """The demo states of :func:`textures` with light-transport channels (masking, multiscatter
    random in [0, 1] per texel and state), written as float32 EXR."""
    import numpy as np

    from pilefit import brush
    from pilefit.states import STATES
    from pilefit.textures import write_texture

    d = tmp_path_factory.mktemp("terms_states")
    rng = np.random.default_rng(13)
    for s, p in zip(STATES, brush.demo_states((48, 64), seed=11)):
        write_texture(d / f"{s}.exr", dict(p, masking=rng.uniform(0, 1, (48, 64)), multiscatter=rng.uniform(0, 1, (48, 64))))
    return d


@pytest.fixture(scope="session")
def synthetic_states():
    """The ground truth of `make run`'s synthetic dataset (64 x 64, seed 0), float64."""
    import numpy as np

    from pilefit.btf.synth import synthetic_params
    from pilefit.states import STATES

    return [{k: v.astype(np.float64) for k, v in synthetic_params(64, 64, s, 0).items()} for s in STATES]


@pytest.fixture(scope="module")
def viewer(browser, textures):
    """The viewer page of one test file: the plane with the field equal to the texture (one
    repeat), one sample per pixel."""
    from viewer_support import open_viewer

    server, page = open_viewer(browser, textures, "repeats=1&ss=1&w=256&h=192")
    yield page
    page.close()
    server.shutdown()


# --------------------------------------------------------------------------- numba (tests/numba_support.py)


@pytest.fixture(scope="session", autouse=True)
def numba_kernels(tmp_path_factory):
    """The kernels the tests use compiled into the run's numba cache before the first test, once
    per run and sources (the xdist workers share it: one compiles, the other waits), so that
    no test, command or pipeline job of the run compiles a kernel another one compiles beside
    it (tests/numba_support.py). Skipped with ``PILEFIT_TEST_WARM=0``."""
    import os

    if os.environ.get("PILEFIT_TEST_WARM", "1") == "0":
        return None
    import pilefit  # noqa: F401  (points NUMBA_CACHE_DIR at the cache of these sources)
    from numba_support import warm

    cache = os.environ.get("NUMBA_CACHE_DIR")
    if not cache or not os.path.isdir(cache):
        return None
    return warm(tmp_path_factory.mktemp("numba-warm"), cache)
