"""Analysis of episode records: summaries, bootstrap intervals, the Pareto front."""
