"""The signal-source FMU that makes an exported SSP self-contained: a scenario's reference or disturbance as
a component, whose outputs are the signal and its derivatives."""
