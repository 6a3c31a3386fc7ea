"""glTF 2.0 export: the standard material fitted per texel to eq. 5 (approximate).

* :mod:`pilefit.gltf.brdf`: the closed-form glTF BRDF (metal-rough core, KHR_materials_anisotropy,
  KHR_materials_sheen, normal map) as the Khronos texts define it.
* :mod:`pilefit.gltf.fit`: its per-texel least-squares fit to eq. 5 over the Dome 1 pairs, and
  the approximation error in dB (the fit PSNR's definition).
* :mod:`pilefit.gltf.export`: ``pilefit export TEX.exr --to gltf -o OUT.gltf|.glb``.
"""

from .brdf import PARAM_NAMES, eval_gltf, eval_gltf_batch
from .fit import approximation_error, fit_gltf, fit_texture, initial_guess

__all__ = ["PARAM_NAMES", "eval_gltf", "eval_gltf_batch", "fit_gltf", "fit_texture", "initial_guess",
           "approximation_error"]
