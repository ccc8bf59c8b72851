"""Tools built on the library: the benchmark, the parameter sweep and the C export."""
