"""``pilefit info FILE.btf``: print a BTF's header as JSON."""

from __future__ import annotations

import json
import math


def register(sub):
    p = sub.add_parser("info", help="print the header of a DFMF .btf file as JSON",
                       description="Print the header of a DFMF .btf file (size, directions, colour model, "
                                   "compression, physical scale) as JSON; an unknown number is null.")
    p.add_argument("file", help="a DFMF .btf file")
    p.add_argument("--xml", action="store_true", help="include the (possibly long) XML field")
    p.set_defaults(func=run)


def _json_safe(value):
    """``value`` with every NaN or infinite float replaced by None (JSON has no NaN: ``null``)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def run(args):
    # deferred: the library loads when the command runs (pilefit --help and the parser stay fast)
    from ..btf import btf_header

    info = btf_header(args.file)
    if not args.xml:
        info["xml"] = f"<{len(info['xml'])} characters; --xml to show>" if info["xml"] else ""
    print(json.dumps(_json_safe(info), indent=2, allow_nan=False))
    return 0
