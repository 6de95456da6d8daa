"""Foundations: settings, the run-folder format, files, locks, threads, errors."""
