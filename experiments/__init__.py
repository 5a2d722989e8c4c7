"""Experiments: pipeline steps, sweeps and campaigns (local pool or Ray), result files, plots, rerun logs."""
