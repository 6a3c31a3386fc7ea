"""Writes OUT_DIR/<state>.btf and OUT_DIR/truth/<state>.exr for each brushing state, plus
OUT_DIR/dataset.json. Images above 64 x 64 texels are rendered and written block by block (bounded
memory: about 2 GB for 512 x 512 at K = 64); the memory and disk space needed are checked first.

``pilefit synth OUT_DIR``: write the synthetic brushed-fabric dataset (BTFs + ground truth); the
first paragraph above is its ``--help`` description.
"""

from __future__ import annotations

import json

from ..btf.effects import DEFAULT_EFFECTS, DENSE_VALUES_MAX
from ..states import STATES
from ..terms import LOBE2_EXPONENT


_DEFAULT = object()  # "--compression not given" (None means lossless)


def _k(text):
    if text.lower() in ("none", "off", "0"):
        return None
    return int(text)


def register(sub):
    p = sub.add_parser("synth", help="synthesise brushed-fabric BTFs (DFMF) with ground-truth textures",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("out_dir", help="output folder (created)")
    p.add_argument("--width", type=int, default=64, help="texels per row (default 64)")
    p.add_argument("--height", type=int, default=64, help="texel rows (default 64)")
    p.add_argument("--states", nargs="+", default=list(STATES), choices=list(STATES), metavar="STATE",
                   help="brushing states (default: all eight)")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the random parameters, noise and height field (default 0)")
    p.add_argument("--fabric", choices=("blobs", "suede"), default="blobs",
                   help="the ground truth's fabric: 'blobs', isotropic blobs of about one texel, the same in "
                        "every state (default), or 'suede', finer-grained and streaked along each state's "
                        "brushing direction, with the statistics of the real Alcantara fits (docs/textures.md)")
    p.add_argument("--clean", action="store_true",
                   help="eq. 5 plus 1%% relative noise only, stored losslessly (overrides the defaults "
                        "below; explicit effect options still apply)")
    p.add_argument("--noise", type=float, default=None, help=f"relative noise (default {DEFAULT_EFFECTS['noise']})")
    p.add_argument("--noise-floor", type=float, default=None,
                   help=f"absolute noise (default {DEFAULT_EFFECTS['noise_floor']})")
    p.add_argument("--shadowing", type=float, default=None,
                   help=f"grazing shadowing/masking strength in [0, 1] (default {DEFAULT_EFFECTS['shadowing']})")
    p.add_argument("--interreflection", type=float, default=None,
                   help=f"interreflection strength (default {DEFAULT_EFFECTS['interreflection']})")
    p.add_argument("--second-lobe", type=float, default=None, metavar="W",
                   help="a second, broader specular lobe of weight W in [0, 1] (off by default): the specular "
                        f"part becomes ks ((1 - W) D(sigma) + W D(sigma ** {LOBE2_EXPONENT:g}))")
    p.add_argument("--parallax", type=float, default=None,
                   help=f"misregistration, texels per unit tan(theta_o) (default {DEFAULT_EFFECTS['parallax']})")
    p.add_argument("--height-field", type=float, default=None, metavar="AMPLITUDE",
                   help="physical parallax (off by default): a structured pile height field of AMPLITUDE / 4 "
                        "to AMPLITUDE texels (plus --parallax as the plane offset), seeded by --seed, sampled "
                        "bilinearly along each view ray; its map is written as the truth's height channel")
    p.add_argument("--compression", type=_k, default=_DEFAULT,
                   help=f"DFMF components K, or 'none' for lossless (default {DEFAULT_EFFECTS['compression']})")
    p.add_argument("--colour-model", type=int, choices=(0, 11), default=0,
                   help="DFMF colour model: 0 plain RGB, 11 log-YUV of btflib (default 0)")
    p.add_argument("--scalar", choices=("half", "float", "double"), default="float",
                   help="the type of the stored values (default float)")
    p.add_argument("--in-memory", type=float, default=None, metavar="GB",
                   help="render a state in memory when its values fit in this many GB (default "
                        f"{DENSE_VALUES_MAX / 1e9:g}: 64 x 64 texels); larger states are rendered block by "
                        "block, which needs little memory but, with compression, keeps the rendered blocks "
                        "in a temporary file beside the output (12 bytes per texel and pair; blocks that do "
                        "not fit on the disk are rendered again); the two give the same values to float32 rounding")
    p.set_defaults(func=run)


def _in_memory(args):
    if args.in_memory is None:
        return DENSE_VALUES_MAX
    if not args.in_memory >= 0:  # also NaN
        raise ValueError(f"--in-memory must be a number of GB >= 0, got {args.in_memory}")
    return int(min(args.in_memory, 1e12) * 1e9)


def _check_request(args, eff):
    """Refuse sizes that are empty or cannot fit in memory or on disk, before any work."""
    # deferred: the library loads when the command runs (pilefit --help and the parser stay fast)
    from ..btf import dome1_directions
    from ..btf.dfmf_write import btf_file_bytes, check_free_space
    from ..btf.synth import synth_memory
    from ._guards import check_memory, check_writable

    for name, v in (("--width", args.width), ("--height", args.height)):
        if v < 1:
            raise ValueError(f"{name} must be >= 1 texel, got {v}")
    check_writable(args.out_dir, folder=True)
    d = dome1_directions()
    size = f"--width {args.width} --height {args.height}"
    need, mode = synth_memory(args.width, args.height, len(d), len(d), eff["compression"],
                              args.colour_model, views=d, parallax=eff["parallax"], max_bytes=_in_memory(args),
                              height_field=bool(eff.get("height_field")))
    how = ("rendered block by block" if mode == "blocks"
           else "rendered in memory; a smaller --in-memory renders it block by block")
    check_memory(need, f"{size} ({how})")
    rows, cols = len(d) ** 2, args.width * args.height
    k = min(rows, cols) if eff["compression"] is None else min(eff["compression"], rows, cols)
    disk = len(args.states) * btf_file_bytes(args.width, args.height, rows, k, args.scalar, n_views=len(d))
    check_free_space(f"{args.out_dir}/dataset.json", disk)


#: The config schema's names of the synthetic dataset's knobs -> this command's options.
_OPTION = {"effects.height_field.amplitude": "--height-field", "effects.height_field.seed": "--seed",
           "effects.height_field": "--height-field"}


def _option(key):
    """``'effects.noise_floor'`` -> ``'--noise-floor'``: the option a schema key comes from."""
    return _OPTION.get(key, "--" + key.rsplit(".", 1)[-1].replace("_", "-"))


def _check_schema(args, eff):
    """The options checked against the config schema's ``synthetic`` bounds: the one validation.

    ``--width``, ``--height`` (at most 65536), ``--seed`` (``0 <= seed < 2**59``) and the
    effects (finite, e.g. ``--parallax`` at most 1000 texels); ValueError naming the option.
    """
    # deferred: the library loads when the command runs (pilefit --help and the parser stay fast)
    from ..config_schema import ConfigError, check_section

    section = {"width": args.width, "height": args.height, "seed": args.seed, "effects": eff,
               "fabric": args.fabric}
    try:
        check_section(section, ("definitions", "dataset", "properties", "synthetic"), "")
    except ConfigError as exc:
        lines = []
        for problem in str(exc).split("; "):
            key, _, msg = problem.partition(": ")
            lines.append(f"{_option(key)}: {msg}")
        raise ValueError("; ".join(lines)) from None


def run(args):
    # deferred: the library loads when the command runs (pilefit --help and the parser stay fast)
    from ..btf.effects import CLEAN_EFFECTS, DEFAULT_EFFECTS
    from ..btf.effects import resolve_effects

    eff = dict(CLEAN_EFFECTS if args.clean else DEFAULT_EFFECTS)
    for key in ("noise", "noise_floor", "shadowing", "interreflection", "parallax"):
        v = getattr(args, key)
        if v is not None:
            eff[key] = v
    if args.compression is not _DEFAULT:
        eff["compression"] = args.compression
    if args.second_lobe is not None:
        eff["second_lobe"] = args.second_lobe
    if args.height_field is not None:
        eff["height_field"] = {"amplitude": args.height_field, "seed": args.seed}
    _check_schema(args, eff)
    if args.height_field is not None or args.second_lobe is not None:
        eff = resolve_effects(eff)  # checked before any work
    _check_request(args, eff)
    # deferred: the library loads when the command runs (pilefit --help and the parser stay fast)
    from ..btf.synth import synthesize_dataset

    res = synthesize_dataset(out_dir=args.out_dir, width=args.width, height=args.height, states=args.states,
                      seed=args.seed, effects=eff, colour_model=args.colour_model, scalar=args.scalar,
                      max_bytes=_in_memory(args), fabric=args.fabric)
    print(json.dumps(res, indent=2))
    return 0
