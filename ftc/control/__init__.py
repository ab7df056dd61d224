"""The controller as data and laws: the gains file, and the batched laws of the reference
model (5), the adaptive fuzzy observer (7) and the PID-FTTC law (8).
"""
