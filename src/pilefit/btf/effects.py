"""The physical effects of a synthetic capture, and their presets (plain data, no imports).

Kept apart from the renderer so that the command line and the workflow can show and check
the defaults without loading the compiled synthesis.
"""

from __future__ import annotations

__all__ = ["DEFAULT_EFFECTS", "CLEAN_EFFECTS", "OFF_EFFECTS", "EFFECT_KEYS", "DENSE_VALUES_MAX"]

#: Realistic default: every effect on, DFMF compressed to 64 components.
DEFAULT_EFFECTS = dict(noise=0.01, noise_floor=2e-4, shadowing=0.5, interreflection=0.05,
                       parallax=0.5, compression=64)

#: Clean data for recovery tests: eq. 5 plus 1 % relative noise, stored losslessly.
CLEAN_EFFECTS = dict(noise=0.01, noise_floor=0.0, shadowing=0.0, interreflection=0.0,
                     parallax=0.0, compression=None)

#: Every effect off: a missing key in an ``effects`` dict means this.
OFF_EFFECTS = dict(noise=0.0, noise_floor=0.0, shadowing=0.0, interreflection=0.0, parallax=0.0,
                   compression=None)

#: Every key an ``effects`` dict may hold; ``height_field`` and ``second_lobe`` are opt-in.
EFFECT_KEYS = frozenset(DEFAULT_EFFECTS) | {"height_field", "second_lobe"}

#: Largest rendered values (float32 bytes) a synthesis keeps in memory (64 x 64 texels at the
#: 151 x 151 Dome 1 pairs are 1.12e9); larger images are rendered and written block by block.
DENSE_VALUES_MAX = 1_250_000_000
