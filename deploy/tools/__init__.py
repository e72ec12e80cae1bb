"""The commands built on the runs: simulate, bench, faults, compare, identify, sweep."""
