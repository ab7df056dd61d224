"""Files, safely: atomic writes, defensive reads, names that become file names, and output
directories that one run owns.
"""
