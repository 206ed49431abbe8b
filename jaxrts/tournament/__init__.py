"""The tournament framework (thesis chapter 6, Appendix C): a round-robin over maps and agents
played vmapped in JAX (or in the Java engine against the original Java bots), its results CSV,
and the five ranking metrics (win rate, Nash averaging, α-Rank, Copeland, regret) with reports.

`metrics` needs only numpy/scipy; `config` validates a JSON config before any game runs;
`runner` plays and resumes; `java_mode` drives the Java engine; `report` writes JSON and plots.
Command line: `python -m jaxrts.tournament CONFIG.json`."""
