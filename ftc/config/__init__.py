"""What a user asks for, from files: scenario and campaign TOML, the checks they share, and
the pass criteria. Everything is checked here, before any work starts.
"""
