"""``pilefit demo``: evaluate eq. 5 for a few texels and print a small table (smoke check)."""

from __future__ import annotations

import numpy as np


def register(sub):
    p = sub.add_parser("demo", help="evaluate the BRDF of eq. 5 on a few directions and print it")
    p.add_argument("--sigma", type=float, nargs=2, default=(0.3, 0.8), metavar=("SX", "SY"))
    p.set_defaults(func=run)


def run(args):
    from ..model import eval_brdf

    theta = np.radians([0, 30, 60, 80])
    wi = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], -1)
    wo = wi * np.array([-1, 1, 1])
    f = eval_brdf(wi, wo, np.array([0, 0, 0, 1.0]), np.array(args.sigma), np.ones(3), 0.05 * np.ones(3))
    print("theta_deg  f_R (mirror configuration, ks=1, kd=0.05)")
    for t, v in zip(np.degrees(theta), f[:, 0]):
        print(f"{t:9.1f}  {v:.6f}")
    return 0
