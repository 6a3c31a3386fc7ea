"""The physical effects of a synthetic capture, their presets and their checks (no numba, no SciPy).

Kept apart from the renderer so that the command line and the workflow can show and check
the defaults without loading the compiled synthesis.
"""

from __future__ import annotations

import math

__all__ = ["DEFAULT_EFFECTS", "CLEAN_EFFECTS", "OFF_EFFECTS", "EFFECT_KEYS", "DENSE_VALUES_MAX",
           "resolve_effects", "resolve_height_field"]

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


def resolve_effects(effects):
    """The complete effects dict: ``None`` -> :data:`DEFAULT_EFFECTS`; missing keys are off; checked."""
    eff = dict(DEFAULT_EFFECTS if effects is None else OFF_EFFECTS)
    if effects is not None:
        unknown = set(effects) - EFFECT_KEYS
        if unknown:
            raise ValueError(f"unknown effects {sorted(unknown)}; known: {sorted(EFFECT_KEYS)}")
        eff.update(effects)
    for k in ("noise", "noise_floor", "shadowing", "interreflection", "parallax"):
        v = float(eff[k])
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"effect {k} must be a finite number >= 0, got {eff[k]!r}")
        eff[k] = v
    if eff["shadowing"] > 1:
        raise ValueError(f"effect shadowing must be in [0, 1], got {eff['shadowing']}")
    c = eff["compression"]
    if c is not None and (int(c) != c or c < 1):
        raise ValueError(f"effect compression must be None or a component count >= 1, got {c!r}")
    if "second_lobe" in eff:  # kept out of the dict when off, so the defaults stay as they were
        v = float(eff.pop("second_lobe"))
        if not (math.isfinite(v) and 0.0 <= v <= 1.0):
            raise ValueError(f"effect second_lobe must be in [0, 1], got {v!r}")
        if v > 0:
            eff["second_lobe"] = v
    if "height_field" in eff:  # kept out of the dict when off, so the defaults stay as they were
        hf = resolve_height_field(eff.pop("height_field"))
        if hf is not None:
            eff["height_field"] = hf
    return eff


_HF_KEYS = {"amplitude", "seed", "tilt"}


def resolve_height_field(spec):
    """Checked ``height_field`` effect: None (off) or ``{amplitude, seed, tilt}``.

    ``amplitude`` > 0 texels (default 2: heights 0.5-2), ``seed`` int >= 0 (default 0),
    ``tilt`` (2,) texels of height per texel along columns and rows (default (0, 0)).
    """
    if spec is None or spec is False:
        return None
    if not isinstance(spec, dict):
        raise ValueError(f"effect height_field must be null or a mapping {{amplitude, seed, tilt}}, got {spec!r}")
    unknown = set(spec) - _HF_KEYS
    if unknown:
        raise ValueError(f"effect height_field: unknown keys {sorted(unknown)}; known: {sorted(_HF_KEYS)}")
    amp = float(spec.get("amplitude", 2.0))
    if not (math.isfinite(amp) and 0 < amp <= 100):
        raise ValueError(f"effect height_field: amplitude must be in (0, 100] texels, got {spec.get('amplitude')!r}")
    seed = spec.get("seed", 0)
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ValueError(f"effect height_field: seed must be a whole number >= 0, got {seed!r}")
    tilt = [float(a) for a in spec.get("tilt", (0.0, 0.0))]
    if len(tilt) != 2 or not all(math.isfinite(a) and abs(a) <= 1 for a in tilt):
        raise ValueError(f"effect height_field: tilt must be two numbers in [-1, 1], got {spec.get('tilt')!r}")
    return {"amplitude": amp, "seed": int(seed), "tilt": tilt}
