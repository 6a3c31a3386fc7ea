# Tiny config for the workflow tests: 2 states of 16 x 16 texels, few pairs, the 'fast' preset.
datasets:
  synthetic:
    synthetic: {width: 16, height: 16, seed: 0}
states: [center_left, top_right]
tile_size: 8
preset: fast
fit:
  n_pairs: 256
  max_iterations: 20
outputs: [textures, previews, diagnostics, renders]
diagnostics:
  glyph_stride: 4
