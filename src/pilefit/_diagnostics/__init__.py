"""Private parts of :mod:`pilefit.diagnostics`: scales, PyVista scenes, the cross-state summary.

Import the public names from :mod:`pilefit.diagnostics`.
"""
