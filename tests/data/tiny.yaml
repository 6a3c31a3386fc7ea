# Tiny config for the workflow tests: 2 states of 16 x 16 texels, few pairs, the 'fast' preset.
# The detection the pipeline does by default (registration, fit terms and pair_weights auto) is
# switched off here, so that these tests keep checking the paper's DAG and channels; the
# detection has its own tests (tests/test_detect.py).
datasets:
  synthetic:
    synthetic: {width: 16, height: 16, seed: 0}
states: [center_left, top_right]
tile_size: 8
preset: fast
fit:
  n_pairs: 256
  max_iterations: 20
  terms: none
  pair_weights: uniform
register: {enabled: false}
outputs: [textures, previews, diagnostics, renders]
diagnostics:
  glyph_stride: 4
