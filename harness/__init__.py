"""hosmc harness: the fmpy co-simulation master, scenarios, metrics and the `hosmc` command line."""
__version__ = "0.1.0"
