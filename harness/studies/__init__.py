"""Studies over many runs: metrics, sweeps, tuning, the comparisons, the paper's tables, plots."""
