# Software of every rule (used with `--software-deployment-method conda`): Python 3.11 and the
# pilefit package of this checkout with its pinned dependencies (pyproject.toml). The default
# runs (`make run`, the profiles) use the checkout's .venv instead.
channels:
  - conda-forge
  - nodefaults
dependencies:
  - python=3.11
  - pip
  - pip:
      - "-e ../..[slurm]"
