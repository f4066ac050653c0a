"""Benchmarks behind ``flowviz bench``: each times the project against a named reference."""
