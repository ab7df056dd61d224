"""The validation suite (``ftc validate``) as a library: scenarios in, gains resolved, runs
batched through the engine, criteria judged, outputs written.
"""
