"""Co-simulation of the controller library against a plant FMU: scenarios, the fmpy master
loop, MCAP logs, summaries, figures, reports, frequency analysis, campaigns and the `cosim` CLI."""
