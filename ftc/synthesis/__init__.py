"""LMI synthesis and certification (section 3 of the paper, reconstructed).

* :mod:`ftc.synthesis.lmi`: solver hygiene helpers (Clarabel, symmetric blocks, margins).
* :mod:`ftc.synthesis.error_system`: vertex matrices of the closed-loop error system.
* :mod:`ftc.synthesis.certificate`: :func:`certify`, a common Lyapunov matrix re-checked in
  numpy.
* :mod:`ftc.synthesis.design`: :func:`design_gains`, the certified LMI design.
* :mod:`ftc.synthesis.theorem1`: Theorem 1 reconstructed (``--method paper``).
* :mod:`ftc.synthesis.assemble`: the gains file from the solved matrices, for both designs.

Import the submodules directly; this package imports nothing heavy at import time.
"""
