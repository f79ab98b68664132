"""Co-simulation master over FMPy: slaves, algorithms, observers, scenarios, execution."""
