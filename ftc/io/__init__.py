"""Outputs people read: trajectory tables, report.json, JUnit XML, Rerun recordings and their
reader, the paper's figures.
"""
