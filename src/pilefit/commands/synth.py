"""``pilefit synth OUT_DIR``: write the synthetic brushed-fabric dataset (BTFs + ground truth)."""

from __future__ import annotations

import json


_DEFAULT = object()  # "--compression not given" (None means lossless)


def _k(text):
    if text.lower() in ("none", "off", "0"):
        return None
    return int(text)


def register(sub):
    from ..btf.synth import DEFAULT_EFFECTS
    from ..states import STATES

    p = sub.add_parser("synth", help="synthesise brushed-fabric BTFs (DFMF) with ground-truth textures",
                       description="Writes OUT_DIR/<state>.btf and OUT_DIR/truth/<state>.exr for each "
                                   "brushing state, plus OUT_DIR/dataset.json.")
    p.add_argument("out_dir")
    p.add_argument("--width", type=int, default=64)
    p.add_argument("--height", type=int, default=64)
    p.add_argument("--states", nargs="+", default=list(STATES), choices=list(STATES), metavar="STATE",
                   help="brushing states (default: all eight)")
    p.add_argument("--seed", type=int, default=0)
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
    p.add_argument("--parallax", type=float, default=None,
                   help=f"misregistration, texels per unit tan(theta_o) (default {DEFAULT_EFFECTS['parallax']})")
    p.add_argument("--compression", type=_k, default=_DEFAULT,
                   help=f"DFMF components K, or 'none' for lossless (default {DEFAULT_EFFECTS['compression']})")
    p.add_argument("--colour-model", type=int, choices=(0, 11), default=0)
    p.add_argument("--scalar", choices=("half", "float", "double"), default="float")
    p.set_defaults(func=run)


def run(args):
    from ..btf.synth import CLEAN_EFFECTS, DEFAULT_EFFECTS, synthesize_dataset

    eff = dict(CLEAN_EFFECTS if args.clean else DEFAULT_EFFECTS)
    for key in ("noise", "noise_floor", "shadowing", "interreflection", "parallax"):
        v = getattr(args, key)
        if v is not None:
            eff[key] = v
    if args.compression is not _DEFAULT:
        eff["compression"] = args.compression
    res = synthesize_dataset(args.out_dir, width=args.width, height=args.height, states=args.states,
                             seed=args.seed, effects=eff, colour_model=args.colour_model, scalar=args.scalar)
    print(json.dumps(res, indent=2))
    return 0
