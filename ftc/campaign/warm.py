"""Imported by the campaign process pool's fork server
(:data:`ftc.campaign.executors.FORKSERVER_PRELOAD`): loads the compiled engine once
(:func:`ftc.campaign.executors.warm_engine`, from numba's cache), so that every worker
forked from the server starts with it instead of loading it again (0.4 s each)."""

from ftc.campaign.executors import warm_engine

warm_engine()
