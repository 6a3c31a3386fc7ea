"""Benchmark drivers of pilefit (not part of the installed package).

Run each as a script from the repository root, ``.venv/bin/python benchmarks/NAME.py``, or as a
module, ``.venv/bin/python -m benchmarks.NAME``. Imports point one way:
``sweep -> scaling, stability -> point -> common`` (``scaling`` starts ``scaling_worker.py`` as a
separate process); ``common`` (one core per process, data sets, config) and ``point`` (one
measured fit) are what the drivers share. No benchmark imports a test module: helpers shared with
the tests live in :mod:`pilefit.testing` (``tests/test_imports.py`` checks both).
"""
