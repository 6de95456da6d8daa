"""Reports: tables, statistics, verdicts and figures from run folders (never JAX)."""
