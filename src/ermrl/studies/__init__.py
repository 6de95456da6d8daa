"""Studies: grids into runs, sweeps on a pool or Ray, the declared analysis."""
