"""Simulation: the batched closed-loop engine on the MuJoCo plant, its exogenous signals,
the actuator and its faults, online metrics, trajectory columns, run sizes and the
model-mismatch statistics. The engine is handed gains and models; it designs nothing and
knows nothing of files.
"""
