# Config of benchmarks/sweep.py (issue 8): the speed / accuracy sweep, the preset check,
# the stability table and the scaling runs. Option names are those of pilefit.fit.DEFAULTS.
size: 16                 # texels per side of every sweep dataset
seed: 1                  # seed of the synthetic fabric and of the fit's random choices (tuning seed)
test_seed: 7             # unseen seed on which the presets' claims are checked
check_size: 12           # texels per side of the preset check
state: center_right      # brushing state of the synthetic data
real_fit: top_left       # ../shared/data/alcantara-fits/<name>.npz, rendered with eq. 5 + 1 % noise
real_offset: [60, 60]    # first row, column of the crop
datasets: [clean, realistic, real]
repeat: 2                # the LM points time the initial guess + solver this many times (minimum kept)
per_texel_solver_texels: 16   # per-texel solvers (nlopt, scipy) fit the first rows only (this many texels)
baseline: {preset: balanced}
axes:                    # varied one at a time around the baseline
  n_pairs: [256, 1024, 4096, 8192, 0]    # 0 = all 151 x 151 = 22801 pairs
  ndf: [[16, 1], [32, 1], [32, 4], [64, 4], [64, 16]]   # [ndf_resolution, ndf_samples]
  solver: [lm, "nlopt:LD_LBFGS", "nlopt:LD_SLSQP", "nlopt:LD_MMA", "nlopt:LN_BOBYQA", "nlopt:LN_NELDERMEAD", scipy]
  max_iterations: [5, 10, 25, 50, 200, 1024]
  ftol: [1.0e-4, 1.0e-6, 1.0e-10, 1.0e-14]
  dtype: [float32, float64]
  mode: [rgb, luminance]
combos:                  # whole option sets (preset candidates)
  - {label: "preset fast", preset: fast}
  - {label: "preset accurate", preset: accurate}
  - label: "cand 256p ndf16x1 it25 f32"
    overrides: {n_pairs: 256, ndf_resolution: 16, ndf_samples: 1, max_iterations: 25, ftol: 1.0e-6, dtype: float32}
  - label: "cand 512p ndf16x1 it25 f32"
    overrides: {n_pairs: 512, ndf_resolution: 16, ndf_samples: 1, max_iterations: 25, ftol: 1.0e-6, dtype: float32}
  - label: "cand 1024p ndf16x1 it25"
    overrides: {n_pairs: 1024, ndf_resolution: 16, ndf_samples: 1, max_iterations: 25, ftol: 1.0e-6}
  - label: "cand 2048p ndf32x1 it50"
    overrides: {n_pairs: 2048, ndf_resolution: 32, ndf_samples: 1, max_iterations: 50, ftol: 1.0e-8}
  - label: "cand 4096p ndf32x1 it50"
    overrides: {n_pairs: 4096, ndf_resolution: 32, ndf_samples: 1, max_iterations: 50, ftol: 1.0e-8}
  - label: "cand 8192p ndf32x4 it50"
    overrides: {n_pairs: 8192, ndf_resolution: 32, ndf_samples: 4, max_iterations: 50, ftol: 1.0e-8}
  - label: "cand all ndf32x4 it50"
    overrides: {n_pairs: 0, ndf_resolution: 32, ndf_samples: 4, max_iterations: 50, ftol: 1.0e-10}
pareto:
  dataset: real          # the presets are chosen on this dataset's front (the real fits' parameters;
                         # on 'realistic' the parallax bias makes every point within ~1 dB)
  error: appearance_err_median   # RMSE of the fitted vs the true model over all 22801 pairs / max
  fast_factor: 10.0      # fast: cheapest within 20 dB of the best truth PSNR
  balanced_factor: 3.0   # balanced: cheapest within 9.5 dB
  accurate_factor: 1.05  # accurate: cheapest within 0.4 dB of the best (timing and MC noise)
stability:
  size: 6                # texels per side of each extreme case
  seed: 3
scaling:
  tiles: [4, 8, 16, 24]          # tile side, texels fitted = tile^2 (one tile)
  texels: [64, 128, 256, 384]     # texel count (rows of a 16-wide region, 16 x 16 tiles)
  data_size: 24
  preset: balanced
quick:                   # --quick: ~1-2 minutes
  size: 8
  check_size: 6
  datasets: [clean, realistic]
  per_texel_solver_texels: 8
  axes:
    n_pairs: [256, 1024]
    ndf: [[16, 1], [32, 2]]
    solver: [lm, "nlopt:LD_LBFGS", scipy]
    max_iterations: [10, 50]
    dtype: [float32]
    mode: [luminance]
  combos: [{label: "preset fast", preset: fast}]
  pareto: {dataset: realistic, error: appearance_err_median, fast_factor: 10.0, balanced_factor: 3.0}
  stability: {size: 3, seed: 3}
  scaling: {tiles: [4, 8], texels: [16, 64], data_size: 8, preset: fast}
