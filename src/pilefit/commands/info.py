"""``pilefit info FILE.btf``: print a BTF's header as JSON."""

from __future__ import annotations

import json


def register(sub):
    p = sub.add_parser("info", help="print the header of a DFMF .btf file as JSON")
    p.add_argument("file")
    p.add_argument("--xml", action="store_true", help="include the (possibly long) XML field")
    p.set_defaults(func=run)


def run(args):
    from ..btf import btf_header

    info = btf_header(args.file)
    if not args.xml:
        info["xml"] = f"<{len(info['xml'])} characters; --xml to show>" if info["xml"] else ""
    print(json.dumps(info, indent=2))
    return 0
