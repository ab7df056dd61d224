"""Outputs people read: trajectory tables, report.json, JUnit XML, Rerun recordings and their
reader, the paper's figures, the HTML reports (:mod:`ftc.io.html`).
"""
