"""``pilefit register IN.btf -o HEIGHT.exr [--set key=value ...]``: a BTF's parallax height map.

The pipeline's ``register`` stage for one file (:func:`pilefit.parallax.write_height_map`): the
pile's height field from cross-view consistency and each view's own shift, written as a texture
(channels ``height``, ``relative``, ``confidence``). ``pilefit fit IN.btf --height HEIGHT.exr``
then fits the BTF read through it.
"""

from __future__ import annotations

#: The estimate's knobs (the config's ``register`` section), their types and defaults.
KNOBS = {"max_tan": 2.0, "z_min": -1.0, "z_max": 5.0, "z_step": 0.1, "window": 0.5, "min_confidence": 0.05,
         "min_gain": 0.3, "view_search": 0.6, "smoothness": 0.2, "contrast_window": 2.0, "min_fit_gain_db": 0.5, "fit_check_texels": 64}


def register(sub):
    p = sub.add_parser("register", help="estimate the parallax height map of a BTF file (an EXR texture)",
                       description="Estimate the pile's parallax height map of a BTF file from the consistency "
                                   "of its views, and write it as an EXR texture (channels height, relative, "
                                   "confidence) that 'pilefit fit --height' reads.")
    p.add_argument("btf", help="input .btf (DFMF)")
    p.add_argument("-o", "--output", required=True, help="output .exr (the height map)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one knob of the estimate (repeatable): "
                        + ", ".join(f"{k} (default {v:g})" for k, v in KNOBS.items()))
    p.set_defaults(func=run)


def parse_knobs(items):
    """``KEY=VALUE`` strings -> the estimate's knobs (:data:`KNOBS` with the overrides).

    Checked as the config's ``register`` section (:func:`pilefit.workflow_config.check_register_knobs`: the
    schema's bounds, finite numbers, ``z_max > z_min``, at most 10000 candidate heights);
    ValueError naming a bad one.
    """
    # deferred: the library loads when the command runs (pilefit --help and the parser stay fast)
    from ..workflow_config import check_register_knobs

    knobs = dict(KNOBS)
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or key not in KNOBS:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE with KEY one of {', '.join(KNOBS)}")
        try:
            knobs[key] = float(value)
        except ValueError:
            raise ValueError(f"--set {item!r}: {value!r} is not a number") from None
    try:
        return check_register_knobs(knobs, prefix="")
    except ValueError as exc:
        raise ValueError(f"--set: {exc}") from None


def run(args):
    # deferred: the library loads when the command runs (pilefit --help and the parser stay fast)
    from ..btf import read_btf
    from ..fit.register_check import registration_steps
    from ..parallax import write_height_map

    from ._guards import check_register_memory, check_suffix, check_writable, refuse_overwrite

    k = parse_knobs(args.overrides)
    refuse_overwrite(args.output, [args.btf])
    check_writable(args.output)
    check_suffix(args.output, (".exr",), "an OpenEXR texture")
    btf = read_btf(args.btf)
    check_register_memory(btf, k)
    kw, select = registration_steps(k)
    est = write_height_map(btf, args.output, select=select, **kw)
    print(f"wrote {args.output}: model {est['model']}, plane offset {est['offset']:.3f} texels, tilt "
          f"{est['tilt'][0]:+.4f} {est['tilt'][1]:+.4f}, {est['views_used']} views; {est['note']}")
    return 0
